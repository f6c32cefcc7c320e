"""The Lift task's scene for the simulator backends, exported from a live robosuite environment
through the robosuite layer; ``LiftObserver`` computes the task's state vector from MuJoCo's
data as robosuite's sensors do."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from diffsim_guide.types import Scene
from eval.tasks.lift.signals import STATE_DIM, STATE_LAYOUT
from eval.tasks.robosuite_env import ArmObserver, quat_xyzw, robot_indices
from eval.tasks.robosuite_env import export_scene as robosuite_scene

if TYPE_CHECKING:  # robosuite is imported only where an environment is built
    from eval.tasks.lift.env import LiftEnv


class LiftObserver(ArmObserver):
    """The Lift task's state vector (``ArmObserver``): the cube's pose and its offset from the hand."""

    def object_entry(self, d, eef_pos: np.ndarray) -> np.ndarray:
        cube = d.xpos[self.object_body].copy()
        return np.concatenate([cube, quat_xyzw(d.xquat[self.object_body]), cube - eef_pos])

    def object_batch(self, xpos, xquat, eef_pos, xp) -> list:
        cube = xpos[:, self.object_body]
        return [cube, quat_xyzw(xquat[:, self.object_body]), cube - eef_pos]


def export_scene(env: LiftEnv) -> Scene:
    """The scene of ``env``'s current episode (call after ``reset``)."""
    ids = robot_indices(env)
    cube = int(env.env.cube_body_id)
    observe = LiftObserver(layout=STATE_LAYOUT, object_body=cube, **ids)
    return robosuite_scene(env, observe, STATE_DIM, object_bodies=(cube,))
