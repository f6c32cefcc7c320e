"""The Can task's reference scene for the simulator backends, exported from a live robosuite
environment: the MuJoCo model, the controllers' parameters and the observation function."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from diffsim_guide.sim.controller import ControllerParams
from diffsim_guide.types import Scene
from eval.tasks.can.signals import SLICES, STATE_DIM, STATE_LAYOUT

if TYPE_CHECKING:  # robosuite is imported only where an environment is built
    from eval.tasks.can.env import CanEnv


def _quat_xyzw(wxyz):
    return wxyz[..., [1, 2, 3, 0]]


def _quat_mul(a, b, xp=np):
    """Hamilton products of wxyz quaternions [..., 4] (MuJoCo's mju_mulQuat, batched)."""
    aw, ax, ay, az = xp.moveaxis(a, -1, 0)
    bw, bx, by, bz = xp.moveaxis(b, -1, 0)
    return xp.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def _rotate(v, q, xp=np):
    """Vectors [..., 3] rotated by unit wxyz quaternions [..., 4] (mju_rotVecQuat, batched)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2 * xp.cross(u, v)
    return v + w * t + xp.cross(u, t)


@dataclass
class CanObserver:
    """The Can task's state vector from an MjData with fresh kinematics (plain data, so that a
    scene can be pickled and checked on a machine without robosuite)."""

    can_body: int
    eef_body: int
    eef_site: int
    grip_qpos: np.ndarray
    arm_qpos: np.ndarray
    arm_qvel: np.ndarray

    def __call__(self, m, d) -> np.ndarray:
        s = np.zeros(STATE_DIM)
        can_pos, can_q = d.xpos[self.can_body].copy(), _quat_xyzw(d.xquat[self.can_body])
        eef_pos, eef_q = d.site_xpos[self.eef_site].copy(), _quat_xyzw(d.xquat[self.eef_body])
        # can pose in the gripper's frame, as robosuite's relative-pose sensors define it
        inv_q = np.zeros(4)
        mujoco.mju_negQuat(inv_q, d.xquat[self.eef_body])
        rel_p = np.zeros(3)
        mujoco.mju_rotVecQuat(rel_p, can_pos - eef_pos, inv_q)
        rel_q = np.zeros(4)
        mujoco.mju_mulQuat(rel_q, inv_q, d.xquat[self.can_body])
        s[SLICES["object"]] = np.concatenate([can_pos, can_q, rel_p, _quat_xyzw(rel_q)])
        s[SLICES["robot0_eef_pos"]] = eef_pos
        s[SLICES["robot0_eef_quat"]] = eef_q
        s[SLICES["robot0_gripper_qpos"]] = d.qpos[self.grip_qpos]
        s[SLICES["robot0_joint_pos"]] = d.qpos[self.arm_qpos]
        s[SLICES["robot0_joint_vel"]] = d.qvel[self.arm_qvel]
        return s

    def batch(self, xpos, xquat, site_xpos, qpos, qvel, xp=np):
        """The state vectors [K, D] of K worlds from their fresh kinematics (``xpos`` [K, nbody,
        3], ``xquat`` [K, nbody, 4], ``site_xpos`` [K, nsite, 3]) and physics state (``qpos``,
        ``qvel``): ``__call__`` for many worlds at once, for engines that compute kinematics on
        their device (a GPU batch of ten thousand worlds over 16 steps is 160,000 calls).
        ``xp``: the array module (numpy, or ``jax.numpy`` for an engine that differentiates
        through it); the entries are concatenated in ``STATE_LAYOUT``'s order."""
        can_pos, can_wxyz = xpos[:, self.can_body], xquat[:, self.can_body]
        eef_pos, eef_wxyz = site_xpos[:, self.eef_site], xquat[:, self.eef_body]
        inv_q = eef_wxyz * xp.asarray([1.0, -1.0, -1.0, -1.0])  # mju_negQuat: the conjugate
        rel_p = _rotate(can_pos - eef_pos, inv_q, xp)
        rel_q = _quat_mul(inv_q, can_wxyz, xp)
        parts = {"object": [can_pos, _quat_xyzw(can_wxyz), rel_p, _quat_xyzw(rel_q)],
                 "robot0_eef_pos": [eef_pos], "robot0_eef_quat": [_quat_xyzw(eef_wxyz)],
                 "robot0_gripper_qpos": [qpos[:, self.grip_qpos]], "robot0_joint_pos": [qpos[:, self.arm_qpos]],
                 "robot0_joint_vel": [qvel[:, self.arm_qvel]]}
        return xp.concatenate([x for key, _ in STATE_LAYOUT for x in parts[key]], 1)


def export_scene(env: CanEnv) -> Scene:
    """The scene of ``env``'s current episode (call after ``reset``)."""
    e = env.env
    robot = e.robots[0]
    arm = robot.part_controllers["right"]
    m = e.sim.model._model
    arm_act = np.array(robot._ref_actuators_indexes_dict["right"])
    grip_act = np.array(robot._ref_actuators_indexes_dict["right_gripper"])
    params = ControllerParams(
        qpos_idx=np.array(arm.qpos_index), qvel_idx=np.array(arm.qvel_index),
        arm_actuators=arm_act, arm_ctrl_range=m.actuator_ctrlrange[arm_act].copy(),
        grip_actuators=grip_act, grip_ctrl_range=m.actuator_ctrlrange[grip_act].copy(),
        eef_site=m.site(arm.ref_name).id, origin_pos=np.array(arm.origin_pos), origin_ori=np.array(arm.origin_ori),
        kp=np.array(arm.kp, float), kd=np.array(arm.kd, float), output_min=np.array(arm.output_min), output_max=np.array(arm.output_max),
        input_min=np.array(arm.input_min), input_max=np.array(arm.input_max), initial_joint=np.array(arm.initial_joint),
        uncoupling=bool(arm.uncoupling), grip_speed=float(robot.gripper["right"].speed),
    )
    eef_name = robot.robot_model.eef_name
    observe = CanObserver(
        can_body=int(e.obj_body_id["Can"]),
        eef_body=int(m.body(eef_name["right"] if isinstance(eef_name, dict) else eef_name).id),
        eef_site=int(params.eef_site),
        grip_qpos=np.array([m.jnt_qposadr[m.joint(j).id] for j in robot.gripper["right"].joints]),
        arm_qpos=np.asarray(params.qpos_idx), arm_qvel=np.asarray(params.qvel_idx))
    # PickPlaceCan keeps the other three objects out of play: they drop from their perch far
    # from the table onto the floor and rest there
    parked = tuple(int(e.obj_body_id[name]) for name in e.obj_names if name != "Can")
    # the robot's bodies but its gripper's (the arm's links, its base and the mount): the can
    # touches the fingers, the bins and the table, never these
    arm = tuple(b for b in range(m.nbody) if m.body(b).name.startswith((robot.robot_model.naming_prefix, "fixed_mount")))
    return Scene(model=m, controller=params, substeps=int(round(e.control_timestep / e.model_timestep)), observe=observe,
                 state_dim=STATE_DIM, action_dim=7, parked_bodies=parked, xml=e.sim.model.get_xml(),
                 object_bodies=(int(e.obj_body_id["Can"]),), arm_bodies=arm)
