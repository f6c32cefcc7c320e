"""robosuite's PickPlaceCan as the experiment uses it, with exact save and restore.

Panda, the default OSC_POSE composite controller, 20 Hz, horizon 500 (robomimic's Can mh),
``ignore_done``, no rendering. Observations are robomimic's low-dim keys plus joint
positions and velocities, concatenated by ``signals.state_from_obs`` into the state vector
every dynamics backend uses. ``CanEnv`` is the task's ``TaskEnv``
(``diffsim_guide.types``), on the robosuite layer (``eval/tasks/robosuite_env.py``).
"""

from __future__ import annotations

import numpy as np

from diffsim_guide.types import Scene
from eval.tasks.can.signals import STATE_LAYOUT
from eval.tasks.robosuite_env import RobosuiteEnv, env_kwargs

ENV_NAME = "PickPlaceCan"
HORIZON = 500
CONTROL_FREQ_HZ = 20
ACTION_DIM = 7
LIFT_M = 0.01  # the transport window opens when the can is this far above its start height

ENV_KWARGS = env_kwargs(HORIZON, CONTROL_FREQ_HZ)


class CanEnv(RobosuiteEnv):
    """One PickPlaceCan environment. ``reset(seed)`` is deterministic in the seed."""

    def __init__(self):
        super().__init__(ENV_NAME, ENV_KWARGS, STATE_LAYOUT)
        self.can_z0 = float("nan")
        self.in_bin: list[bool] = []  # per state of the episode so far: the can in the target bin
        self._lifted = False

    # -- episode ---------------------------------------------------------------------------
    def _began(self):
        self.can_z0 = float(self._obs["Can_pos"][2])
        self.in_bin, self._lifted = [], False
        self._stepped()

    def _stepped(self):
        can = self._obs["Can_pos"]
        self.in_bin.append(self.in_target_bin(can))
        self._lifted = self._lifted or bool(can[2] >= self.can_z0 + LIFT_M)

    def in_phase(self, phase: str) -> bool:
        """'transport': the can has been lifted ``LIFT_M`` above its start at some step so far."""
        if phase != "transport":
            raise ValueError(f"the Can task's phases are ('transport',), got {phase!r}")
        return self._lifted

    def obs(self) -> dict:
        """robomimic's low-dim observation dict (robosuite's ``object-state`` as ``object``)."""
        o = self._obs
        # robomimic's order; robosuite 1.5's object-state orders the same parts differently
        obj = np.concatenate([o["Can_pos"], o["Can_quat"], o["Can_to_robot0_eef_pos"], o["Can_to_robot0_eef_quat"]])
        return {**o, "object": obj}

    def in_target_bin(self, can_pos) -> bool:
        return not self.env.not_in_bin(np.asarray(can_pos), self.env.object_id)

    def scene(self) -> Scene:
        """The current episode's scene for the simulator engines."""
        from eval.tasks.can.scene import export_scene

        return export_scene(self)
