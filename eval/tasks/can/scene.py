"""The Can task's reference scene for the simulator backends, exported from a live robosuite
environment: the MuJoCo model, the controllers' parameters and the observation function."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from diffsim_guide.types import Scene
from eval.tasks.can.signals import SLICES, STATE_DIM, STATE_LAYOUT
from eval.tasks.robosuite_env import export_scene as robosuite_scene
from eval.tasks.robosuite_env import quat_mul, quat_xyzw, robot_indices, rotate

if TYPE_CHECKING:  # robosuite is imported only where an environment is built
    from eval.tasks.can.env import CanEnv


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
        can_pos, can_q = d.xpos[self.can_body].copy(), quat_xyzw(d.xquat[self.can_body])
        eef_pos, eef_q = d.site_xpos[self.eef_site].copy(), quat_xyzw(d.xquat[self.eef_body])
        # can pose in the gripper's frame, as robosuite's relative-pose sensors define it
        inv_q = np.zeros(4)
        mujoco.mju_negQuat(inv_q, d.xquat[self.eef_body])
        rel_p = np.zeros(3)
        mujoco.mju_rotVecQuat(rel_p, can_pos - eef_pos, inv_q)
        rel_q = np.zeros(4)
        mujoco.mju_mulQuat(rel_q, inv_q, d.xquat[self.can_body])
        s[SLICES["object"]] = np.concatenate([can_pos, can_q, rel_p, quat_xyzw(rel_q)])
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
        rel_p = rotate(can_pos - eef_pos, inv_q, xp)
        rel_q = quat_mul(inv_q, can_wxyz, xp)
        parts = {"object": [can_pos, quat_xyzw(can_wxyz), rel_p, quat_xyzw(rel_q)],
                 "robot0_eef_pos": [eef_pos], "robot0_eef_quat": [quat_xyzw(eef_wxyz)],
                 "robot0_gripper_qpos": [qpos[:, self.grip_qpos]], "robot0_joint_pos": [qpos[:, self.arm_qpos]],
                 "robot0_joint_vel": [qvel[:, self.arm_qvel]]}
        return xp.concatenate([x for key, _ in STATE_LAYOUT for x in parts[key]], 1)


def export_scene(env: CanEnv) -> Scene:
    """The scene of ``env``'s current episode (call after ``reset``)."""
    e = env.env
    ids = robot_indices(env)
    observe = CanObserver(can_body=int(e.obj_body_id["Can"]), eef_body=ids["eef_body"], eef_site=ids["eef_site"],
                          grip_qpos=ids["grip_qpos"], arm_qpos=ids["arm_qpos"], arm_qvel=ids["arm_qvel"])
    # PickPlaceCan keeps the other three objects out of play: they drop from their perch far
    # from the table onto the floor and rest there
    parked = tuple(int(e.obj_body_id[name]) for name in e.obj_names if name != "Can")
    return robosuite_scene(env, observe, STATE_DIM, object_bodies=(int(e.obj_body_id["Can"]),), parked_bodies=parked)
