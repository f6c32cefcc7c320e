"""A toy task small enough for the default test suite: a point mass in a plane that reaches a
goal, with two modes of demonstration (an arc above the line to the goal, one below) and the
wish "stay below the line", ``G(hand_y < 0.1)``.

The scene is a MuJoCo XML of a few lines: two slide joints with damping, two motors that the
actions drive directly (``DirectControl``), 20 Hz actions of 5 physics steps. It goes through
everything the Can task does (the runner, the sampler, the learned and the mujoco backends,
the datasets, the fidelity check) in seconds.
"""

from __future__ import annotations

import copy
from contextlib import contextmanager
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from diffsim_guide.types import DirectControl, Scene, SignalSpec, SimState

XML = """
<mujoco model="toy_reach">
  <option timestep="0.01" integrator="implicitfast"/>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1" contype="0" conaffinity="0" rgba="0.85 0.85 0.8 1"/>
    <camera name="top" pos="0.25 0 0.9" xyaxes="1 0 0 0 1 0"/>
    <geom name="goal" type="cylinder" pos="0.5 0 0" size="0.05 0.001" contype="0" conaffinity="0" rgba="0.2 0.7 0.3 1"/>
    <geom name="line" type="box" pos="0.25 0.1 0" size="0.5 0.003 0.001" contype="0" conaffinity="0" rgba="0.8 0.2 0.2 1"/>
    <body name="hand" pos="0 0 0.05">
      <joint name="x" type="slide" axis="1 0 0" damping="4"/>
      <joint name="y" type="slide" axis="0 1 0" damping="4"/>
      <geom name="hand" type="sphere" size="0.03" mass="0.5" contype="0" conaffinity="0" rgba="0.2 0.3 0.9 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="fx" joint="x" ctrlrange="-2 2"/>
    <motor name="fy" joint="y" ctrlrange="-2 2"/>
  </actuator>
</mujoco>
"""
SUBSTEPS = 5
GOAL = np.array([0.5, 0.0])
GOAL_RADIUS_M = 0.05
LINE_Y_M = 0.1
STATE_LAYOUT = (("hand_pos", 2), ("hand_vel", 2))
SIGNAL_TABLE = (
    SignalSpec("hand_x", "m", 0.05, "the point mass's position, x"),
    SignalSpec("hand_y", "m", 0.05, "the point mass's position, y"),
    SignalSpec("hand_speed", "m/s", 0.1, "the point mass's speed"),
    SignalSpec("goal_dist", "m", 0.05, "distance to the goal at (0.5, 0)"),
)


def toy_signals(state, prev=None) -> dict:
    """state: [..., 4] (numpy or torch) -> {name: [...]}; the speed is the state's own
    velocity, so ``prev`` is not needed."""
    if state.shape[-1] != 4:
        raise ValueError(f"state has {state.shape[-1]} entries, the toy layout has 4")
    lib = np if isinstance(state, np.ndarray) else torch
    x, y, vx, vy = state[..., 0], state[..., 1], state[..., 2], state[..., 3]
    return {"hand_x": x, "hand_y": y, "hand_speed": lib.sqrt(vx**2 + vy**2 + 1e-12),
            "goal_dist": lib.sqrt((x - GOAL[0]) ** 2 + (y - GOAL[1]) ** 2 + 1e-12)}


@dataclass
class ToyObserver:
    """The state vector from an MjData (plain data: picklable)."""

    def __call__(self, m, d) -> np.ndarray:
        return np.r_[d.qpos[:2], d.qvel[:2]]

    def batch(self, xpos, xquat, site_xpos, qpos, qvel, xp=np):
        """K worlds at once (``CanObserver.batch``'s form; ``xp``: numpy or jax.numpy)."""
        return xp.concatenate([qpos[:, :2], qvel[:, :2]], 1)


class ToyEnv:
    """The toy task's ``TaskEnv``: plain MuJoCo, no robosuite."""

    def __init__(self):
        self.model = mujoco.MjModel.from_xml_string(XML)
        self.data = mujoco.MjData(self.model)
        self.timestep = 0
        self._ulp_up = False

    def reset(self, seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:2] = rng.uniform(-0.03, 0.03, 2)
        mujoco.mj_forward(self.model, self.data)
        self.timestep = 0
        return self.state()

    def step(self, action) -> tuple[np.ndarray, bool]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (2,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 2 finite numbers, got {action!r}")
        lo, hi = self.model.actuator_ctrlrange[:, 0], self.model.actuator_ctrlrange[:, 1]
        ctrl = lo + (np.clip(action, -1.0, 1.0) + 1.0) / 2.0 * (hi - lo)
        self.data.ctrl[:] = np.nextafter(ctrl, np.inf) if self._ulp_up else ctrl
        mujoco.mj_step(self.model, self.data, SUBSTEPS)
        self.timestep += 1
        return self.state(), self.success()

    def success(self) -> bool:
        return bool(np.linalg.norm(self.data.qpos[:2] - GOAL) < GOAL_RADIUS_M)

    def obs(self) -> dict:
        return {"hand_pos": self.data.qpos[:2].copy(), "hand_vel": self.data.qvel[:2].copy()}

    def state(self) -> np.ndarray:
        return np.r_[self.data.qpos[:2], self.data.qvel[:2]]

    def in_phase(self, phase: str) -> bool:
        raise ValueError(f"the toy task has no phases, got {phase!r}")

    def get_state(self) -> SimState:
        return SimState(copy.copy(self.data), np.zeros(0), self.timestep, self.obs(), self.state())

    def physics_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos, self.data.qvel

    def model_data(self):
        return self.model, self.data

    def set_state(self, s: SimState) -> np.ndarray:
        mujoco.mj_copyData(self.data, self.model, s.data)
        self.timestep = s.timestep
        return self.state()

    def scene(self) -> Scene:
        ctrl = DirectControl(actuators=np.arange(2), ctrl_range=self.model.actuator_ctrlrange.copy())
        return Scene(model=self.model, controller=ctrl, substeps=SUBSTEPS, observe=ToyObserver(), state_dim=4, action_dim=2)

    @contextmanager
    def controls_one_ulp_up(self):
        self._ulp_up = True
        try:
            yield
        finally:
            self._ulp_up = False

    def close(self) -> None:
        pass


class ToyTask:
    name = "toy"
    action_dim = 2
    state_dim = 4
    state_layout = STATE_LAYOUT
    obs_keys = ("hand_pos", "hand_vel")
    signal_table = SIGNAL_TABLE
    frozen_action_dims = ()
    wm_modeled = (0, 1, 2, 3)
    default_spec = f"G(hand_y < {LINE_Y_M})"
    phases = ()
    horizon_steps = 60
    span_after_success = 0
    prediction_horizon = 16
    steps_after_success = 2
    eval_seed_base = 1_000_000
    rollout_seed_base = 2_000_000
    default_policy = "checkpoints/toy_policy.pt"
    default_wm = "checkpoints/toy_wm.pt"
    default_data = "runs/toy/demos.hdf5"
    default_valid_data = ""  # nothing shipped: the toy task's demonstrations take seconds
    fidelity_keys = ("hand_pos_m",)
    comparison_phases = ("free",)  # phase_of's one answer
    camera = "top"  # the videos' view from above: the goal (green) and the line y = 0.1 (red)
    progress_signals = ("goal_dist",)
    progress_definition = f"-(goal_dist - {GOAL_RADIUS_M}): the point mass nears the goal; 0 from success on"

    def make_env(self) -> ToyEnv:
        return ToyEnv()

    def signals(self, states, prev=None) -> dict:
        return toy_signals(states, prev)

    def progress(self, signals: dict):
        """Minus the way left to the goal's disc (success), in metres; 0 inside it."""
        d = signals["goal_dist"] - GOAL_RADIUS_M
        return -(d.clamp(min=0.0) if isinstance(d, torch.Tensor) else np.clip(d, 0.0, None))

    def contact(self, states):
        """The point mass touches nothing."""
        return np.zeros(len(states), bool)

    def episode_metrics(self, states: np.ndarray, env) -> dict:
        y = np.asarray(states)[:, 1]
        return {"max_y_m": float(y.max()), "violation": bool(y.max() > LINE_Y_M)}

    def summarize(self, episodes: list[dict]) -> dict:
        return {"max_y_m_mean": float(np.mean(np.array([e["max_y_m"] for e in episodes], dtype=float))),
                "violation": float(np.mean([e["violation"] for e in episodes])),
                "violation_count": int(np.sum([e["violation"] for e in episodes]))}

    def episode_rates(self) -> tuple:
        return (("Above the line (%)", "violation"),)

    def table_columns(self) -> tuple:
        return (("Max y (m)", "max_y_m_mean", "{:.3f}"), ("Above the line (%)", "violation", "pct"))

    def table_note(self) -> str:
        return ""

    def plots(self, episodes, summary, out_dir) -> None:
        pass  # the generic plots are enough

    def pose_deviation(self, a: np.ndarray, b: np.ndarray) -> dict:
        return {"hand_pos_m": np.abs(a[:, :2] - b[:, :2]).max(1)}

    def phase_of(self, env) -> str:
        return "free"

    def add_demo_arguments(self, group) -> None:
        """The two-arc demonstrator has no options."""

    def demo_options(self, args) -> dict:
        return {}

    def generate_demos(self, num: int, out, seed: int = 0, workers: int = 1, **options) -> dict:
        from eval.tasks.toy.demos import generate

        if options:
            raise ValueError(f"the toy demonstrator takes no options, got {sorted(options)}")
        return generate(num, out, seed)


TASK = ToyTask()
