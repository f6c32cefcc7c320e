"""robosuite's Lift as this project uses it, on the robosuite layer
(``eval/tasks/robosuite_env.py``).

Panda, the default OSC_POSE composite controller, 20 Hz, horizon 300, ``ignore_done``, no
rendering. The cube (half size 2.0-2.2 cm, any yaw) starts within 3 cm of the table's centre;
robosuite counts success once its centre is 4 cm above the table top (about 2 cm of lift).
``reset`` takes one settling step (``SETTLE_ACTION``) before the episode's first state.
"""

from __future__ import annotations

import numpy as np

from diffsim_guide.types import Scene
from eval.tasks.lift.signals import STATE_LAYOUT
from eval.tasks.robosuite_env import RobosuiteEnv, env_kwargs

ENV_NAME = "Lift"
HORIZON = 300
CONTROL_FREQ_HZ = 20
ACTION_DIM = 7
LIFT_M = 0.01  # the lifted phase opens when the cube is this far above its start height
SETTLE_ACTION = np.r_[np.zeros(6), -1.0]  # reset's one step: the arm held, the gripper opening

ENV_KWARGS = env_kwargs(HORIZON, CONTROL_FREQ_HZ)


class LiftEnv(RobosuiteEnv):
    """One Lift environment. ``reset(seed)`` is deterministic in the seed."""

    def __init__(self):
        super().__init__(ENV_NAME, ENV_KWARGS, STATE_LAYOUT)
        self.cube_z0 = float("nan")
        self._lifted = False

    def _seeded(self):
        # Lift builds its placement sampler once and keeps its generator: without this the
        # cube's placement would depend on the episodes before
        self.env.placement_initializer.rng = self.env.rng

    def _began(self):
        # robosuite places the cube 1 cm above the table: one control step with the arm held and
        # the gripper opening lets it drop, so that an episode starts at rest (its first step
        # would otherwise show a 0.23 m/s fall that no policy causes or can avoid)
        self._obs, _, _, _ = self.env.step(SETTLE_ACTION)
        self.cube_z0 = float(self._obs["cube_pos"][2])
        self._lifted = False

    def _stepped(self):
        self._lifted = self._lifted or bool(self._obs["cube_pos"][2] >= self.cube_z0 + LIFT_M)

    def in_phase(self, phase: str) -> bool:
        """'lifted': the cube has been ``LIFT_M`` above its start at some step so far."""
        if phase != "lifted":
            raise ValueError(f"the Lift task's phases are ('lifted',), got {phase!r}")
        return self._lifted

    def obs(self) -> dict:
        """robomimic's low-dim observation dict (robosuite's ``object-state`` as ``object``)."""
        o = self._obs
        return {**o, "object": np.concatenate([o["cube_pos"], o["cube_quat"], o["gripper_to_cube_pos"]])}

    def scene(self) -> Scene:
        """The current episode's scene for the simulator engines."""
        from eval.tasks.lift.scene import export_scene

        return export_scene(self)
