"""The Lift task's scene for the simulator backends, exported from a live robosuite environment
through the robosuite layer; ``LiftObserver`` computes the task's state vector from MuJoCo's
data as robosuite's sensors do."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from diffsim_guide.types import Scene
from eval.tasks.lift.signals import SLICES, STATE_DIM, STATE_LAYOUT
from eval.tasks.robosuite_env import export_scene as robosuite_scene
from eval.tasks.robosuite_env import quat_xyzw, robot_indices

if TYPE_CHECKING:  # robosuite is imported only where an environment is built
    from eval.tasks.lift.env import LiftEnv


@dataclass
class LiftObserver:
    """The Lift state vector from an MjData with fresh kinematics (plain data: a scene pickles
    and is checked on a machine without robosuite)."""

    cube_body: int
    eef_body: int
    eef_site: int
    grip_qpos: np.ndarray
    arm_qpos: np.ndarray
    arm_qvel: np.ndarray

    def __call__(self, m, d) -> np.ndarray:
        s = np.zeros(STATE_DIM)
        cube, eef = d.xpos[self.cube_body].copy(), d.site_xpos[self.eef_site].copy()
        s[SLICES["object"]] = np.concatenate([cube, quat_xyzw(d.xquat[self.cube_body]), cube - eef])
        s[SLICES["robot0_eef_pos"]] = eef
        s[SLICES["robot0_eef_quat"]] = quat_xyzw(d.xquat[self.eef_body])
        s[SLICES["robot0_gripper_qpos"]] = d.qpos[self.grip_qpos]
        s[SLICES["robot0_joint_pos"]] = d.qpos[self.arm_qpos]
        s[SLICES["robot0_joint_vel"]] = d.qvel[self.arm_qvel]
        return s

    def batch(self, xpos, xquat, site_xpos, qpos, qvel, xp=np):
        """``__call__`` for K worlds at once from their fresh kinematics (``xpos`` [K, nbody, 3],
        ``xquat`` [K, nbody, 4], ``site_xpos`` [K, nsite, 3]) and physics state; ``xp``: numpy
        or ``jax.numpy``."""
        cube, eef = xpos[:, self.cube_body], site_xpos[:, self.eef_site]
        parts = {"object": [cube, quat_xyzw(xquat[:, self.cube_body]), cube - eef],
                 "robot0_eef_pos": [eef], "robot0_eef_quat": [quat_xyzw(xquat[:, self.eef_body])],
                 "robot0_gripper_qpos": [qpos[:, self.grip_qpos]], "robot0_joint_pos": [qpos[:, self.arm_qpos]],
                 "robot0_joint_vel": [qvel[:, self.arm_qvel]]}
        return xp.concatenate([x for key, _ in STATE_LAYOUT for x in parts[key]], 1)


def export_scene(env: LiftEnv) -> Scene:
    """The scene of ``env``'s current episode (call after ``reset``)."""
    ids = robot_indices(env)
    cube = int(env.env.cube_body_id)
    observe = LiftObserver(cube_body=cube, eef_body=ids["eef_body"], eef_site=ids["eef_site"], grip_qpos=ids["grip_qpos"],
                           arm_qpos=ids["arm_qpos"], arm_qvel=ids["arm_qvel"])
    return robosuite_scene(env, observe, STATE_DIM, object_bodies=(cube,))
