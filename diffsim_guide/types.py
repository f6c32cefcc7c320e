"""The types that cross module borders, in one place.

Protocols (what a caller may ask of a component, all of it declared here):

- ``Dynamics``: a predictor of named signals over an action chunk (learned model, simulator);
- ``Engine``: a batch of simulated worlds stepped over an action chunk (MuJoCo C, MuJoCo Warp);
- ``TaskEnv`` and ``Task``: a live episode of a task, and the task itself (its signals, its
  defaults, its metrics), implemented under ``eval/tasks/<name>/``.

Values: ``SimState`` (a saved simulator state), ``Scene`` (what a simulator engine needs of
a task's scene), ``SignalSpec`` (one row of a task's signal table), and the library's
configuration dataclasses ``GuidanceConfig`` and ``SimConfig``, one default per option (the
harness nests them in its ``eval.config.EvalConfig``, saved whole with every run).

Shapes: ``B`` chunks, ``H`` steps, ``A`` action entries, ``D`` state entries, ``N`` worlds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
import torch

if TYPE_CHECKING:  # the controller's module imports nothing of this one, but the engines import both
    from diffsim_guide.sim.controller import ControllerParams


class SetupError(RuntimeError):
    """This machine lacks what a command needs (a package, a system library): refused before any
    work, as bad input is (the command line's exit 2), unlike a failure during the work."""


# -- values ------------------------------------------------------------------------------------


@dataclass
class SimState:
    """A live episode's simulator state, enough to continue it exactly.

    ``data`` is a whole copy of MjData: besides qpos/qvel/act it holds ``qacc_warmstart`` and
    the kinematics that a lite-physics controller reads one substep stale, so a restored
    episode continues bit for bit. ``controller_state`` is what the controllers keep beyond
    MjData (the Panda gripper's accumulated action; empty for direct actuation). An
    environment's own restore also needs ``timestep`` and the observation of that step
    (re-reading sensors would disturb the kinematics); the engines read only the first two.
    ``vector`` is the task's state vector at this state (the signals' ``prev``: speeds).
    """

    data: Any  # mujoco.MjData
    controller_state: np.ndarray
    timestep: int = 0
    obs: dict | None = None
    vector: np.ndarray | None = None


@dataclass
class DirectControl:
    """Actions written to actuators, held over every physics substep of an action (MuJoCo's
    own actuators do the rest): ``ctrl[actuators] = low + (a + 1) / 2 * (high - low)`` for
    actions in [-1, 1]. The controller of simple scenes; robosuite's OSC_POSE and gripper
    controllers are ``diffsim_guide.sim.controller.ControllerParams``."""

    actuators: np.ndarray  # [A] actuator ids, one per action entry
    ctrl_range: np.ndarray  # [A, 2]


@runtime_checkable
class Observer(Protocol):
    """A task's state vector from a simulator's kinematics (plain data: a dataclass, so that a
    scene saved on one machine is rebuilt on another, ``diffsim_guide.plaindata``)."""

    def __call__(self, m, d) -> np.ndarray: ...  # (MjModel, MjData with fresh kinematics) -> state [D]

    # K worlds at once, from their kinematics as an engine computes them on its device: xpos [K,
    # nbody, 3], xquat [K, nbody, 4] (wxyz), site_xpos [K, nsite, 3], qpos [K, nq], qvel [K, nv] ->
    # states [K, D]; ``xp`` the array module: numpy, jax.numpy (MJX) or
    # ``diffsim_guide.sim.warp_adjoint.TORCH`` (the Warp adjoint differentiates through it)
    def batch(self, xpos, xquat, site_xpos, qpos, qvel, xp=np): ...


@dataclass
class Scene:
    """What the simulator engines need of a task's scene, handed over as data (plain data, so
    that a scene recorded on one machine can be checked on another)."""

    model: Any  # mujoco.MjModel
    controller: ControllerParams | DirectControl  # OSC_POSE + gripper, or actions as controls: the engines dispatch on it
    substeps: int  # physics steps per action
    observe: Observer
    state_dim: int
    action_dim: int
    # bodies the task keeps out of play (PickPlaceCan's milk, bread and cereal, resting on the
    # floor far from the table): the engines may switch them off
    parked_bodies: tuple = ()
    # for engines that rebuild the model (MJX: meshes with smaller convex hulls, fewer contacts):
    # its MJCF, the bodies the task manipulates (Can: the can) and the robot's bodies that no
    # object touches in the task (Can: the arm's links and its mount, not the gripper)
    xml: str = ""
    object_bodies: tuple = ()
    arm_bodies: tuple = ()


@dataclass(frozen=True)
class SignalSpec:
    """One row of a task's signal table."""

    name: str
    unit: str  # 'm', 'deg', '1' (a cosine), ...
    scale: float  # a typical magnitude in that unit (what a change of one 'unit of concern' is)
    definition: str


# -- protocols ---------------------------------------------------------------------------------


@runtime_checkable
class TaskEnv(Protocol):
    """One live environment of a task. ``reset(seed)`` is deterministic in the seed."""

    def reset(self, seed: int) -> np.ndarray: ...  # -> state vector [D]

    def step(self, action: np.ndarray) -> tuple[np.ndarray, bool]: ...  # -> (state [D], success)

    def obs(self) -> dict: ...  # the policy's observations by key

    def state(self) -> np.ndarray: ...  # the state vector [D] of the current step

    def in_phase(self, phase: str) -> bool: ...  # whether the episode is in a phase of the task's

    def get_state(self) -> SimState: ...  # the full simulator state (privileged), a copy

    def physics_state(self) -> tuple[np.ndarray, np.ndarray]: ...  # the live (qpos, qvel), read only

    def model_data(self) -> tuple[Any, Any]: ...  # the live (MjModel, MjData), read only (rendering)

    def set_state(self, state: SimState) -> np.ndarray: ...

    def scene(self) -> Scene: ...  # the current episode's scene, for the simulator engines

    def controls_one_ulp_up(self) -> Any: ...  # a context in which ``step`` writes every control one ulp up

    def close(self) -> None: ...


@runtime_checkable
class Task(Protocol):
    """A task: what the runner, the reports, the datasets and the backends need of it.

    ``eval/tasks/README.md`` says what each entry means and how to add a task."""

    name: str
    action_dim: int
    state_dim: int  # the state vector's size (the layout's sizes summed)
    state_layout: tuple  # ((observation key, size), ...) concatenated into the state vector
    obs_keys: tuple  # the policy's observation keys (a subset of the layout's, or others the env gives)
    signal_table: tuple  # (SignalSpec, ...)
    frozen_action_dims: tuple  # action entries guidance never changes (e.g. a sign-thresholded gripper)
    wm_modeled: tuple  # state entries a world model predicts (the rest are held)
    default_spec: str
    phases: tuple  # phase names ``TaskEnv.in_phase`` knows (``guide_during`` may name one)
    horizon_steps: int  # steps of an evaluation episode
    prediction_horizon: int  # steps a policy for the task predicts (train-wm's default, check-sim's chunk)
    steps_after_success: int  # an episode may end this many steps after its first success
    span_after_success: int  # of which the formulas' readings still score this many (0: the span ends at success)
    eval_seed_base: int  # evaluation episodes use eval_seed_base + i
    rollout_seed_base: int  # on-policy data collection uses rollout_seed_base + i
    default_policy: str
    default_wm: str
    default_data: str
    # the shipped validation demonstrations (seeds, actions, observations; "" if none): where
    # check-sim and compare-gradients start when ``default_data`` has not been built
    default_valid_data: str
    fidelity_keys: tuple  # the keys of ``pose_deviation`` (positions in m, rotations in rad)
    comparison_phases: tuple  # every answer of ``phase_of`` (compare-gradients --per-phase fills each)
    camera: str | None  # the scene's camera of the videos (``eval --video``); None: a free camera

    def make_env(self) -> TaskEnv: ...

    # a trace [..., T, D] (numpy or torch) -> {name: [..., T]}, differentiably for torch;
    # ``prev`` [..., D]: the state before the trace's first (for rates such as speeds)
    def signals(self, states, prev=None) -> dict: ...

    def episode_metrics(self, states: np.ndarray, env: TaskEnv) -> dict: ...  # the task's per-episode metrics

    def summarize(self, episodes: list[dict]) -> dict: ...  # the task's metrics over one method's episodes

    def table_columns(self) -> tuple: ...  # ((header, summary key, format), ...) for the report's table

    def episode_rates(self) -> tuple: ...  # ((header, key), ...): booleans of episode_metrics the suite rates

    def table_note(self) -> str: ...  # a line under the table (e.g. the published numbers)

    def plots(self, episodes: list[dict], summary: dict, out_dir) -> None: ...  # the task's own plots

    def pose_deviation(self, a: np.ndarray, b: np.ndarray) -> dict: ...  # states [H, D] x2 -> {key: [H]}

    def add_demo_arguments(self, group) -> None: ...  # the demonstrator's options of ``demos`` (an argparse group)

    def demo_options(self, args) -> dict: ...  # ``generate_demos``' options from the parsed ``demos`` arguments

    def generate_demos(self, num: int, out, seed: int = 0, workers: int = 1, **options) -> dict: ...  # robomimic HDF5

    def phase_of(self, env: TaskEnv) -> str: ...  # the phase of a live state (the gradient comparison's rows)

    # minus the way left to the task's success, in metres: 0 from success on, negative before, gained
    # only by moves that lead there ({name: [..., T]} -> [..., T], numpy or torch; reads the signals
    # ``progress_signals``): guidance's do-no-harm declines a guided chunk that predicts less of it
    # than the policy's own (``progress_tol``), and the budget reads its pace (``progress_budget``)
    progress_signals: tuple
    progress_definition: str

    def progress(self, signals: dict): ...

    # states [T, D] (numpy) -> bool [T]: the hand touches the object (train-wm's --contact-weight)
    def contact(self, states: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class Dynamics(Protocol):
    """A dynamics backend, everything the sampler and the runner ask of it.

    ``rollout`` predicts s_{t+1} .. s_{t+H} as named signals, differentiably w.r.t. the
    actions (torch autograd). ``start(env)`` captures what the backend needs to begin from a
    live episode (the learned model: the state vector; the simulator: the full MjData);
    ``begin_episode(env)`` is called once per episode, after ``reset`` (the simulator takes the
    episode's scene there). ``gradient_in_forward``: the backend estimates its Jacobian in the
    forward pass itself (the simulators), so a sampler checks with a plain rollout first
    whether a chunk needs a gradient at all.

    Lockstep evaluation keeps several episodes live in one process: ``begin_episode`` and
    ``start`` are called for each environment, and ``rollout`` then gets a list of starts, one
    per action row (rows of one episode repeat the same start object)."""

    name: str
    horizon: int
    signals: tuple
    gradient_in_forward: bool

    def begin_episode(self, env: TaskEnv) -> None: ...

    def start(self, env: TaskEnv) -> Any: ...

    def rollout(self, start: Any, actions: torch.Tensor) -> dict: ...  # [B, H, A] -> {name: [B, H]}


@runtime_checkable
class Engine(Protocol):
    """N simulated worlds stepped over an action chunk.

    ``rollout(starts, actions [N, H, A], t0=None, snapshots=False, postures=None) -> states
    [N, H, D]``: ``starts`` one SimState for all worlds or one per world; world i begins at step
    ``t0[i]`` (entries before it are NaN); ``snapshots`` also returns world 0's SimState before
    every step; ``postures`` [N, 7] each world's nullspace posture, for an engine that several
    episodes of one model share (default: the scene's; an engine that serves one episode refuses
    others). ``one_batch``: a batch costs about what one world does (a GPU), so finite
    differences roll every perturbation from the first step in one batch.

    ``adjoint(starts, actions [N, H, A], postures=None) -> (states [N, H, D], pullback)``, where
    ``pullback(g [N, H, D]) -> [N, H, A]`` is the vector-Jacobian product of the rollout: the
    engine's own reverse mode (MJX; MuJoCo Warp's differentiable build), one forward and one
    backward pass. ``has_adjoint`` says whether this engine, as installed, has one; without
    one ``adjoint`` raises NotImplementedError and the gradient is estimated by perturbing
    actions (``sim/gradients.py``). ``threads``: the host threads it steps its worlds with."""

    scene: Scene
    one_batch: bool
    has_adjoint: bool
    threads: int

    def set_scene(self, scene: Scene) -> None: ...  # another episode of the same model

    def rollout(self, starts, actions: np.ndarray, t0=None, snapshots: bool = False, postures=None): ...

    def adjoint(self, starts, actions: np.ndarray, postures=None): ...


# -- configuration -----------------------------------------------------------------------------


def check_finite(name: str, value, low: float | None = None, strict: bool = False, optional: bool = False):
    if value is None and optional:
        return
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if low is not None and (value <= low if strict else value < low):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {low}, got {value!r}")


@dataclass
class GuidanceConfig:
    """How the sampler guides (and ranks): the same for every dynamics backend.

    With ``normalize`` (the default) robustness is counted in the signals' typical scales (the
    task's signal table): ``x < c`` has robustness ``(c - x) / scale(x)``. The temperature and
    the margin are then in those scales too, and with ``unit_step`` every guidance step has the
    norm ``clip`` whatever the gradient's size, so that the same wish written in degrees, in a
    cosine or in metres is guided alike."""

    scale: float = 0.5  # lambda: step along the gradient's direction, normalized action units
    last_k: int | None = 10  # guide only the last k reverse steps (None: all of them)
    target: str = "pred_x0"  # roll the dynamics over the noisy chunk ('sample') or the predicted clean one
    final_steps: int = 5  # plain gradient-ascent steps on a^0
    final_lr: float = 0.5
    # return the final ascent's iterate of highest predicted (exact) robustness instead of its last:
    # a step of fixed size on the smooth objective can lower the exact one
    final_keep_best: bool = False
    semantics: str = "smooth"  # robustness the gradient is taken of: 'smooth' | 'exact'
    temperature: float = 0.1  # of the smooth min/max, in signal scales (with normalize)
    normalize: bool = True  # robustness in the signals' scales (False: in the formula's own units)
    unit_step: bool = True  # every step has norm ``clip`` (False: the gradient, clipped to norm ``clip``)
    clip: float | None = 1.0  # the step's norm per chunk (None: the raw gradient)
    horizon: int | None = None  # steps of predicted future checked (None: the dynamics' horizon)
    truncate: bool = False  # allow a formula whose horizon exceeds the prediction, truncating windows
    rank_samples: int = 16  # N for sample-and-rank
    frozen_dims: tuple = ()  # action entries guidance never changes (the task's frozen_action_dims)
    margin: float | None = 0.2  # guide only chunks whose predicted robustness is below this (None: always)
    # do no harm: execute the guided chunk only where its predicted robustness beats that of the
    # chunk the policy samples from the same noise; elsewhere the policy's own chunk
    decline: bool = True
    # ... and only where it predicts at most this much less of the task's progress (metres, at the
    # prediction's end) than the policy's own chunk (None: the task's progress is not compared),
    # and keeps at least the share ``progress_keep`` of the progress that chunk makes over its
    # prediction (1: all of it, up to the tolerance)
    progress_tol: float | None = 0.02
    progress_keep: float = 0.5
    # ... and gains more than this over its prediction wherever the policy's own gains more (None:
    # no stall test; ``guidance.keeps_task``)
    progress_stall: float | None = 0.005
    # ... unless, at the pace it predicts, the way left at its end takes at most this share of the
    # episode's steps left after the prediction (None: no budget; a slow wish obeyed while there is
    # time: ``guidance.keeps_task``)
    progress_budget: float | None = None
    # sample-and-rank keeps the task as guidance does: only draws that keep the rule (and budget)
    # against the first draw are ranked (False: the paper's plain baseline)
    rank_keeps_task: bool = False
    # time 0 of the formula: the chunk's first predicted step ('chunk'), or the episode's first
    # step ('episode': the trace is the executed states, then the prediction)
    anchor: str = "chunk"
    # with anchor='episode', the steps after the prediction: 'optimistic' (unknown, every atom at its
    # most favourable: a deadline not yet in view costs nothing, what the trace violates still
    # counts) or 'weak' (windows cut at the prediction's end, rtamt's weak bounds)
    future: str = "optimistic"
    # implications' antecedents: 'guided' (the gradient may raise an implication by falsifying its
    # antecedent) or 'held' (read, not changed: only the consequent is guided; stl.held_antecedents)
    antecedents: str = "guided"
    # with a refining dynamics (guided-A+B): the number of guided chunks drawn a chunk, each beside the
    # policy's own from the same noise; B's exact rollout judges all 2 * judge_samples and the best that
    # keeps the task's progress runs (1: the guided chunk against the policy's own). ``judge_during``:
    # judge 'always', or only at the task's contact states (``Task.contact``: the grasp and the release)
    # and guide by A alone elsewhere
    judge_samples: int = 1
    judge_during: str = "always"

    def __post_init__(self):
        self.frozen_dims = tuple(int(d) for d in self.frozen_dims)
        if self.judge_samples < 1:
            raise ValueError(f"judge_samples must be at least 1, got {self.judge_samples}")
        if self.judge_during not in ("always", "contact"):
            raise ValueError(f"judge_during must be 'always' or 'contact', got {self.judge_during!r}")
        if self.antecedents not in ("guided", "held"):
            raise ValueError(f"antecedents must be 'guided' or 'held', got {self.antecedents!r}")
        if self.target not in ("sample", "pred_x0"):
            raise ValueError(f"target must be 'sample' or 'pred_x0', got {self.target!r}")
        if self.anchor not in ("chunk", "episode"):
            raise ValueError(f"anchor must be 'chunk' or 'episode', got {self.anchor!r}")
        if self.future not in ("optimistic", "weak"):
            raise ValueError(f"future must be 'optimistic' or 'weak', got {self.future!r}")

        if self.semantics not in ("exact", "smooth"):
            raise ValueError(f"semantics must be 'exact' or 'smooth', got {self.semantics!r}")
        check_finite("scale", self.scale, 0.0)
        check_finite("final_lr", self.final_lr, 0.0)
        check_finite("temperature", self.temperature, 0.0, strict=True)
        check_finite("clip", self.clip, 0.0, strict=True, optional=True)
        check_finite("margin", self.margin, optional=True)
        check_finite("progress_tol", self.progress_tol, 0.0, optional=True)
        check_finite("progress_keep", self.progress_keep, 0.0)
        if self.progress_keep > 1.0:
            raise ValueError(f"progress_keep is a share of the policy's progress, in [0, 1], got {self.progress_keep}")
        check_finite("progress_budget", self.progress_budget, 0.0, strict=True, optional=True)
        check_finite("progress_stall", self.progress_stall, 0.0, optional=True)
        if self.progress_budget is not None and self.progress_budget > 1.0:
            raise ValueError(f"progress_budget is a share of the steps left, in (0, 1], got {self.progress_budget}")
        if self.last_k is not None and self.last_k < 1:
            raise ValueError(f"last_k must be a positive count or None (every step), got {self.last_k}")
        if self.final_steps < 0:
            raise ValueError(f"final_steps must be >= 0, got {self.final_steps}")
        if self.rank_samples < 1:
            raise ValueError(f"rank_samples must be at least 1, got {self.rank_samples}")
        if self.horizon is not None and self.horizon < 1:
            raise ValueError(f"horizon must be at least 1, got {self.horizon}")


@dataclass
class SimConfig:
    """The simulator backends' options (``mujoco``, ``warp``, ``mjx``)."""

    # the simulator's gradient: the engine's reverse mode ('adjoint': mjx, and warp with MuJoCo Warp's
    # differentiable build), central differences ('fd') or Gaussian smoothing ('smooth'); None: the
    # adjoint where the engine has one, else 'fd'
    estimator: str | None = None
    step: float = 1e-2  # finite-difference step / smoothing sigma, action units
    samples: int = 32  # antithetic pairs of the smoothing estimator
    threads: int = 2  # threads stepping the C engine's worlds
    device: str | None = None  # Warp device of the warp engine (None: Warp's default)
    # step the scene without the parked objects' collisions (None: the engine's default, on for
    # the C engine, off for the Warp engine; ``mujoco_engine.physics_model``)
    prune_parked: bool | None = None

    def __post_init__(self):
        if self.estimator not in (None, "adjoint", "fd", "smooth"):
            raise ValueError(f"estimator must be 'adjoint', 'fd' or 'smooth', got {self.estimator!r}")
        check_finite("sim step", self.step, 0.0, strict=True)
        if self.samples < 1 or self.threads < 1:
            raise ValueError(f"samples and threads must be at least 1, got {self.samples} and {self.threads}")
