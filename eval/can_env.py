"""robosuite's PickPlaceCan as the experiment uses it, with exact save and restore.

Panda, the default OSC_POSE composite controller, 20 Hz, horizon 500 (robomimic's Can mh),
``ignore_done``, no rendering. Observations are robomimic's low-dim keys plus joint
positions and velocities, concatenated by ``eval.signals.state_from_obs`` into the state
vector every dynamics backend uses.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np

from eval.signals import can_signals, state_from_obs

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


def _quiet_robosuite():
    os.environ.setdefault("MUJOCO_GL", "egl")
    for name in ("robosuite", "robosuite_logs"):
        logging.getLogger(name).setLevel(logging.WARNING)
        for h in logging.getLogger(name).handlers:
            h.setLevel(logging.WARNING)


@dataclass
class EnvState:
    """Everything needed to continue a live episode exactly (see DESIGN.md).

    ``data`` is a whole copy of MjData: besides qpos/qvel/act it holds ``qacc_warmstart`` and
    the kinematics that robosuite's lite-physics controller reads one substep stale, so a
    restored episode continues bit-for-bit as the live one would have.
    """

    data: object  # mujoco.MjData copy
    gripper_action: np.ndarray  # the gripper model's current_action
    timestep: int
    obs: dict  # the observation of that step (re-reading sensors would disturb the kinematics)


class CanEnv:
    """One PickPlaceCan environment. ``reset(seed)`` is deterministic in the seed."""

    def __init__(self):
        _quiet_robosuite()
        import robosuite

        _quiet_robosuite()  # robosuite sets its logger's level on import
        self.env = robosuite.make(ENV_NAME, **ENV_KWARGS)
        self.env.rng = np.random.default_rng(0)
        self._obs = None

    # -- episode ---------------------------------------------------------------------------
    def reset(self, seed: int) -> np.ndarray:
        """New episode with can placement and robot noise drawn from ``seed``; returns state."""
        self.env.rng = np.random.default_rng(seed)  # hard reset rebuilds the samplers from it
        self._obs = self.env.reset()
        self.can_z0 = float(self._obs["Can_pos"][2])
        return self.state()

    def step(self, action) -> tuple[np.ndarray, bool]:
        """Apply one 20 Hz action in [-1, 1]^7; returns (state, success)."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (ACTION_DIM,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 7 finite numbers, got {action!r}")
        self._obs, _, _, _ = self.env.step(np.clip(action, -1.0, 1.0))
        return self.state(), self.success()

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
    def get_state(self) -> EnvState:
        import copy

        grip = self.env.robots[0].gripper["right"]
        return EnvState(copy.copy(self.env.sim.data._data), np.array(grip.current_action, copy=True), int(self.env.timestep),
                        {k: np.array(v, copy=True) for k, v in self._obs.items()})

    def set_state(self, s: EnvState) -> np.ndarray:
        """Restore ``s``. The physics continues exactly; the first observation's can-to-eef
        entries may lag one step (robosuite's sensor cache), about 2e-4 here. Nothing here may
        call ``sim.forward()``: it would refresh the one-substep-stale kinematics that
        robosuite's lite-physics controller reads, and the replay would drift."""
        import mujoco

        mujoco.mj_copyData(self.env.sim.data._data, self.env.sim.model._model, s.data)
        self.env.robots[0].gripper["right"].current_action = np.array(s.gripper_action, copy=True)
        self.env.timestep = s.timestep
        for c in self.env.robots[0].composite_controller.part_controllers.values():
            c.new_update = True  # the controller re-reads its state from the restored data
        self._obs = {k: np.array(v, copy=True) for k, v in s.obs.items()}
        return self.state()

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


def transport_window(can_z, in_bin, can_z0: float) -> tuple[int, int]:
    """[start, end) of the transport window of one episode.

    Opens at the first step the can is ``LIFT_M`` above its initial height ``can_z0``, closes
    when it first enters the target bin region after that (or at the episode's end).
    Returns (0, 0) when the can was never lifted.
    """
    can_z = np.asarray(can_z)
    in_bin = np.asarray(in_bin, dtype=bool)
    lifted = np.nonzero(can_z >= can_z0 + LIFT_M)[0]
    if len(lifted) == 0:
        return 0, 0
    start = int(lifted[0])
    entered = np.nonzero(in_bin[start:])[0]
    end = start + int(entered[0]) if len(entered) else len(can_z)
    return start, end


def episode_tilt_stats(states: np.ndarray, in_bin, can_z0: float, limit_deg: float = 5.0) -> dict:
    """Per-episode tilt metrics from its states ``[T, D]``: window, violations, max and mean tilt."""
    sig = can_signals(np.asarray(states))
    tilt = sig["can_tilt_deg"]
    start, end = transport_window(sig["can_z"], in_bin, can_z0)
    win = tilt[start:end]
    return {
        "window": [start, end],
        "violation": bool(len(win) and win.max() > limit_deg),
        "violation_episode": bool(tilt.max() > limit_deg),
        "max_tilt_deg": float(win.max()) if len(win) else float("nan"),
        "tilt_deg_mean": float(win.mean()) if len(win) else float("nan"),
        "max_tilt_deg_episode": float(tilt.max()),
    }

