"""robosuite's PickPlaceCan as the experiment uses it, with exact save and restore.

Panda, the default OSC_POSE composite controller, 20 Hz, horizon 500 (robomimic's Can mh),
``ignore_done``, no rendering. Observations are robomimic's low-dim keys plus joint
positions and velocities, concatenated by ``signals.state_from_obs`` into the state vector
every dynamics backend uses. ``CanEnv`` is the task's ``TaskEnv``
(``diffsim_guide.types``).
"""

from __future__ import annotations

import logging
import os
from contextlib import contextmanager
import numpy as np

from diffsim_guide.types import Scene, SimState
from eval.tasks.can.signals import state_from_obs

log = logging.getLogger(__name__)

ENV_NAME = "PickPlaceCan"
HORIZON = 500
CONTROL_FREQ_HZ = 20
ACTION_DIM = 7
LIFT_M = 0.01  # the transport window opens when the can is this far above its start height

ENV_KWARGS = dict(
    robots="Panda",
    has_renderer=False,
    has_offscreen_renderer=False,
    use_camera_obs=False,
    use_object_obs=True,
    control_freq=CONTROL_FREQ_HZ,
    horizon=HORIZON,
    ignore_done=True,
    reward_shaping=False,
)


# robosuite's notes at every import, about optional parts this project does not use
STARTUP_NOTES = ("private macro file", "setup_macros.py", "robosuite_models", "mink-based whole-body IK")


class _StartupNotes(logging.Filter):
    def filter(self, record) -> bool:
        return not any(note in record.getMessage() for note in STARTUP_NOTES)


def _quiet_robosuite():
    """Before robosuite's first import: its startup notes dropped (a filter on its logger, which
    keeps every other message), its INFO lines off, and an offscreen GL default."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    logger = logging.getLogger("robosuite_logs")  # the logger robosuite's log_utils configures at import
    if not any(isinstance(f, _StartupNotes) for f in logger.filters):
        logger.addFilter(_StartupNotes())
    for name in ("robosuite", "robosuite_logs"):
        logging.getLogger(name).setLevel(logging.WARNING)
        for h in logging.getLogger(name).handlers:
            h.setLevel(logging.WARNING)


class CanEnv:
    """One PickPlaceCan environment. ``reset(seed)`` is deterministic in the seed."""

    def __init__(self):
        _quiet_robosuite()
        import robosuite

        _quiet_robosuite()  # robosuite sets its logger's level on import
        self.env = robosuite.make(ENV_NAME, **ENV_KWARGS)
        self.env.rng = np.random.default_rng(0)
        self._obs = None
        self.can_z0 = float("nan")
        self.in_bin: list[bool] = []  # per state of the episode so far: the can in the target bin
        self._lifted = False

    # -- episode ---------------------------------------------------------------------------
    def reset(self, seed: int) -> np.ndarray:
        """New episode with can placement and robot noise drawn from ``seed``; returns state."""
        self.env.rng = np.random.default_rng(seed)  # hard reset rebuilds the samplers from it
        self._obs = self.env.reset()
        self.can_z0 = float(self._obs["Can_pos"][2])
        self.in_bin, self._lifted = [], False
        self._track()
        return self.state()

    def _track(self):
        can = self._obs["Can_pos"]
        self.in_bin.append(self.in_target_bin(can))
        self._lifted = self._lifted or bool(can[2] >= self.can_z0 + LIFT_M)

    def step(self, action) -> tuple[np.ndarray, bool]:
        """Apply one 20 Hz action in [-1, 1]^7; returns (state, success)."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (ACTION_DIM,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 7 finite numbers, got {action!r}")
        self._obs, _, _, _ = self.env.step(np.clip(action, -1.0, 1.0))
        self._track()
        return self.state(), self.success()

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

    def state(self) -> np.ndarray:
        """The low-dim state vector ``[STATE_DIM]`` of the current step."""
        return state_from_obs(self.obs())

    def success(self) -> bool:
        return bool(self.env._check_success())

    def in_target_bin(self, can_pos) -> bool:
        return not self.env.not_in_bin(np.asarray(can_pos), self.env.object_id)

    # -- exact save / restore --------------------------------------------------------------
    def get_state(self) -> SimState:
        import copy

        grip = self.env.robots[0].gripper["right"]
        return SimState(copy.copy(self.env.sim.data._data), np.array(grip.current_action, dtype=float, copy=True),
                        int(self.env.timestep), {k: np.array(v, copy=True) for k, v in self._obs.items()},
                        self.state())

    def physics_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The live MjData's qpos and qvel (not copies: read them before the next step)."""
        d = self.env.sim.data._data
        return d.qpos, d.qvel

    def model_data(self):
        """The live MjModel and MjData (read only: rendering)."""
        return self.env.sim.model._model, self.env.sim.data._data

    def set_state(self, s: SimState) -> np.ndarray:
        """Restore ``s``. The physics continues exactly; the first observation's can-to-eef
        entries may lag one step (robosuite's sensor cache), about 2e-4 here. Nothing here may
        call ``sim.forward()``: it would refresh the one-substep-stale kinematics that
        robosuite's lite-physics controller reads, and the replay would drift."""
        import mujoco

        mujoco.mj_copyData(self.env.sim.data._data, self.env.sim.model._model, s.data)
        self.env.robots[0].gripper["right"].current_action = np.array(s.controller_state, copy=True)
        self.env.timestep = s.timestep
        for c in self.env.robots[0].composite_controller.part_controllers.values():
            c.new_update = True  # the controller re-reads its state from the restored data
        self._obs = {k: np.array(v, copy=True) for k, v in s.obs.items()}
        return self.state()

    def scene(self) -> Scene:
        """The current episode's scene for the simulator engines."""
        from eval.tasks.can.scene import export_scene

        return export_scene(self)

    @contextmanager
    def controls_one_ulp_up(self):
        """robosuite's env.step with the arm torques its controller writes moved up by one ulp
        at every substep: the difference any other code for the same controller makes (the
        fidelity check's second floor)."""
        e = self.env
        pre_action = e._pre_action
        arm = np.array(e.robots[0]._ref_actuators_indexes_dict["right"])

        def nudged(action, policy_step=False):
            pre_action(action, policy_step)
            ctrl = e.sim.data._data.ctrl
            ctrl[arm] = np.nextafter(ctrl[arm], np.inf)

        e._pre_action = nudged
        try:
            yield
        finally:
            e._pre_action = pre_action

    def flat_sim_state(self) -> np.ndarray:
        """robomimic's ``states`` entry: robosuite's flattened MjSim state (time, qpos, qvel)."""
        return np.array(self.env.sim.get_state().flatten())

    def model_xml(self) -> str:
        return self.env.sim.model.get_xml()

    def env_args(self) -> dict:
        """robomimic's ``env_args`` attribute."""
        return {"env_name": ENV_NAME, "type": 1, "env_kwargs": {**ENV_KWARGS, "controller_configs": self.env.robots[0].composite_controller_config}}

    def close(self):
        self.env.close()
