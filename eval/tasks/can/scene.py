"""The Can task's reference scene for the simulator backends, exported from a live robosuite
environment: the MuJoCo model, the controllers' parameters and the observation function."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from diffsim_guide.types import Scene
from eval.tasks.can.signals import STATE_DIM, STATE_LAYOUT
from eval.tasks.robosuite_env import ArmObserver, quat_mul, quat_xyzw, robot_indices, rotate
from eval.tasks.robosuite_env import export_scene as robosuite_scene

if TYPE_CHECKING:  # robosuite is imported only where an environment is built
    from eval.tasks.can.env import CanEnv


class CanObserver(ArmObserver):
    """The Can task's state vector (``ArmObserver``): the can's pose, and its pose in the
    gripper's frame as robosuite's relative-pose sensors define it."""

    def object_entry(self, d, eef_pos: np.ndarray) -> np.ndarray:
        can_pos, can_q = d.xpos[self.object_body].copy(), quat_xyzw(d.xquat[self.object_body])
        inv_q = np.zeros(4)
        mujoco.mju_negQuat(inv_q, d.xquat[self.eef_body])
        rel_p = np.zeros(3)
        mujoco.mju_rotVecQuat(rel_p, can_pos - eef_pos, inv_q)
        rel_q = np.zeros(4)
        mujoco.mju_mulQuat(rel_q, inv_q, d.xquat[self.object_body])
        return np.concatenate([can_pos, can_q, rel_p, quat_xyzw(rel_q)])

    def object_batch(self, xpos, xquat, eef_pos, xp) -> list:
        can_pos, can_wxyz = xpos[:, self.object_body], xquat[:, self.object_body]
        inv_q = xquat[:, self.eef_body] * xp.asarray([1.0, -1.0, -1.0, -1.0])  # mju_negQuat: the conjugate
        return [can_pos, quat_xyzw(can_wxyz), rotate(can_pos - eef_pos, inv_q, xp), quat_xyzw(quat_mul(inv_q, can_wxyz, xp))]


def export_scene(env: CanEnv) -> Scene:
    """The scene of ``env``'s current episode (call after ``reset``)."""
    e = env.env
    ids = robot_indices(env)
    observe = CanObserver(layout=STATE_LAYOUT, object_body=int(e.obj_body_id["Can"]), **ids)
    # PickPlaceCan keeps the other three objects out of play: they drop from their perch far
    # from the table onto the floor and rest there
    parked = tuple(int(e.obj_body_id[name]) for name in e.obj_names if name != "Can")
    return robosuite_scene(env, observe, STATE_DIM, object_bodies=(int(e.obj_body_id["Can"]),), parked_bodies=parked)
