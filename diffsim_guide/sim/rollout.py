"""The simulator behind the ``Dynamics`` protocol: a batched rollout of the live scene,
differentiated through the engine's adjoint where it has one (``Engine.adjoint``: MJX, MuJoCo
Warp's differentiable build) or with its Jacobian estimated by perturbing actions
(``gradients.py``), as ``SimConfig.estimator`` says.

The ``mujoco``, ``warp`` and ``mjx`` backends (``diffsim_guide/dynamics/``) are this class over
different engines; the gradient estimators and everything above them are shared."""

from __future__ import annotations

from functools import partial
from typing import Callable, NamedTuple

import numpy as np
import torch

from diffsim_guide.sim.controller import ControllerParams
from diffsim_guide.sim.gradients import SimAdjoint, SimRollout, jacobian_fd, jacobian_fd_batch, jacobian_smooth, per_row
from diffsim_guide.types import Engine, Scene, SimConfig, SimState, Task, TaskEnv


class SimStart(NamedTuple):
    """What ``SimDynamics.start`` returns: the live episode's state, the engine of its scene and
    its controller's nullspace posture (per world on an engine shared by several episodes)."""

    state: SimState
    engine: Engine
    posture: np.ndarray | None = None


class SimDynamics:
    """``start``: the live episode's SimState with its engine; ``rollout`` is differentiable
    through the chosen estimator when the actions require grad, a plain batched rollout
    otherwise.

    Several live episodes (lockstep) each get an engine for their environment's scene, except
    on a ``one_batch`` engine (the Warp engine on a GPU): there every episode of the same
    physics (the same compiled model, the same controller but for its posture) shares one
    engine, and the finite differences of all their chunks run in one batch of worlds."""

    def __init__(self, name: str, make_engine: Callable[[Scene], Engine], task: Task, sim: SimConfig,
                 horizon: int | None = None, has_adjoint: bool = False):
        """``horizon``: the steps it predicts (None: the task's ``prediction_horizon``, the policy's
        chunk). ``has_adjoint``: the engines ``make_engine`` builds have an adjoint (``Engine.has_adjoint``)."""
        if sim.estimator == "adjoint" and not has_adjoint:
            raise ValueError(f"the {name} engine has no adjoint here: use --sim-estimator fd or smooth")
        self.name = name
        # a simulator's gradient costs far more than its plain rollout (an estimate: 2*96 rollouts; an adjoint:
        # a taped forward pass, twice a plain one on Warp's CPU device, and the backward): the sampler checks
        # margins with a plain rollout first and takes gradients only of the chunks below them
        self.gradient_in_forward = True
        self._make_engine = make_engine
        self._engines: dict[int, Engine] = {}  # id(env) -> the engine of its scene
        self._postures: dict[int, np.ndarray] = {}  # id(env) -> its episode's posture, on a shared engine
        self._shared: dict[str, Engine] = {}  # physics signature -> a one_batch engine every such episode uses
        self.engine: Engine | None = None  # the engine of the episode begun last
        self.task, self.sim = task, sim
        self.signals = tuple(s.name for s in task.signal_table)
        self.horizon = task.prediction_horizon if horizon is None else horizon
        if self.horizon < 1:
            raise ValueError(f"the {name} dynamics' horizon must be at least 1 step, got {self.horizon}")
        self.frozen = tuple(task.frozen_action_dims)

    def begin_episode(self, env: TaskEnv) -> None:
        """The episode's scene, once: a new engine when the model was rebuilt (robosuite's hard
        reset), else the same engine with the episode's controller parameters; a one_batch
        engine of the same physics whenever there is one."""
        scene = env.scene()
        key = _physics_signature(scene) if self._shared else None  # a digest only where an engine is shared
        engine = self._shared.get(key) if key is not None else None
        if engine is None:
            engine = self._engines.get(id(env))
            if engine is None or scene.model is not engine.scene.model:
                engine = self._make_engine(scene)
            else:
                engine.set_scene(scene)
            if engine.one_batch:
                key = key or _physics_signature(scene)
                if key is not None:
                    self._shared[key] = engine
        if engine in self._shared.values() and isinstance(scene.controller, ControllerParams):  # (direct control: none)
            self._postures[id(env)] = np.asarray(scene.controller.initial_joint, float)
        else:
            self._postures.pop(id(env), None)
        self._engines[id(env)] = self.engine = engine

    def start(self, env: TaskEnv) -> SimStart:
        if id(env) not in self._engines:
            raise RuntimeError("begin_episode(env) must be called before the first rollout")
        return SimStart(env.get_state(), self._engines[id(env)], self._postures.get(id(env)))

    def estimator(self, engine: Engine) -> str:
        """The gradient this backend takes on ``engine``: 'adjoint', 'fd' or 'smooth'
        (``SimConfig.estimator``; None: the adjoint where the engine has one, else 'fd')."""
        name = self.sim.estimator or ("adjoint" if engine.has_adjoint else "fd")
        if name == "adjoint" and not engine.has_adjoint:
            raise ValueError(f"the {self.name} engine has no adjoint here: use --sim-estimator fd or smooth")
        return name

    def states(self, start: SimStart | list, actions: torch.Tensor) -> torch.Tensor:
        """actions [B, H, A] -> states [B, H, D]; ``start`` one for every row or a list of one per row."""
        starts = start if isinstance(start, list) else [start] * actions.shape[0]
        if actions.requires_grad and self.estimator(starts[0].engine) == "adjoint":
            return SimAdjoint.apply(actions, partial(_adjoint, starts))
        if actions.requires_grad:
            return SimRollout.apply(actions, self._estimate(starts))
        a = actions.detach().double().numpy()
        out = np.empty((*a.shape[:2], self.task.state_dim))
        for rows in _groups([s.engine for s in starts]):  # one batch of worlds per engine
            kw = _postures([starts[i] for i in rows])
            out[rows] = starts[rows[0]].engine.rollout([starts[i].state for i in rows], a[rows], **kw)
        return torch.as_tensor(out, dtype=actions.dtype)

    def _estimate(self, starts: list):
        """The batch's Jacobian estimate: on one shared one_batch engine with finite differences,
        every row's perturbations in one batch of worlds; otherwise row by row."""
        engines = {id(s.engine) for s in starts}
        name = self.estimator(starts[0].engine)
        if name == "fd" and len(engines) == 1 and starts[0].engine.one_batch:
            return partial(jacobian_fd_batch, starts[0].engine, [s.state for s in starts], step=self.sim.step,
                           frozen=self.frozen, **_postures(starts))
        if name == "fd":
            return per_row([partial(jacobian_fd, s.engine, s.state, step=self.sim.step, frozen=self.frozen)
                            for s in starts])
        return per_row([partial(jacobian_smooth, s.engine, s.state, sigma=self.sim.step, samples=self.sim.samples,
                                frozen=self.frozen) for s in starts])

    def rollout(self, start: SimStart | list, actions: torch.Tensor) -> dict:
        states = self.states(start, actions)
        starts = start if isinstance(start, list) else [start]
        if any(s.state.vector is None for s in starts):
            return self.task.signals(states)
        prev = torch.stack([torch.as_tensor(s.state.vector, dtype=states.dtype) for s in starts])
        return self.task.signals(states, prev=prev if len(starts) > 1 else prev[0])


def _adjoint(starts: list, actions: np.ndarray):
    """(states [B, H, D], pullback) of the rows through their engines' adjoints, one call per
    engine (a shared engine takes every row of its episodes in one batch of worlds)."""
    out = np.empty((*actions.shape[:2], starts[0].engine.scene.state_dim))
    parts = []
    for rows in _groups([s.engine for s in starts]):
        states, pullback = starts[rows[0]].engine.adjoint([starts[i].state for i in rows], actions[rows],
                                                          **_postures([starts[i] for i in rows]))
        out[rows] = states
        parts.append((rows, pullback))

    def pullback_all(g: np.ndarray) -> np.ndarray:
        grad = np.zeros(actions.shape)
        for rows, pb in parts:
            grad[rows] = pb(g[rows])
        return grad

    return out, pullback_all


def _postures(starts: list) -> dict:
    """The rows' postures as ``rollout``'s keyword, when their engine is shared."""
    if all(s.posture is None for s in starts):
        return {}
    return {"postures": np.stack([s.posture for s in starts])}


def _physics_signature(scene: Scene) -> str | None:
    """A digest of everything the physics depends on but the nullspace posture: the compiled
    model (MuJoCo's binary model) and the other controller parameters. Equal digests: one
    engine steps both scenes' episodes. None for a controller without a posture."""
    import dataclasses

    from diffsim_guide.sim.mujoco_engine import model_hash

    p = scene.controller
    if not isinstance(p, ControllerParams):  # direct control: no posture, nothing to share
        return None
    h = model_hash(scene.model)
    for f in dataclasses.fields(p):
        if f.name != "initial_joint":
            # the controller's fields by name, for the digest
            h.update(f.name.encode() + np.asarray(getattr(p, f.name), float).tobytes())
    h.update(repr((scene.substeps, scene.state_dim, scene.parked_bodies)).encode())
    return h.hexdigest()


def _groups(items: list) -> list[list[int]]:
    """Row indices grouped by object identity, in order of first appearance."""
    groups: dict[int, list[int]] = {}
    for i, x in enumerate(items):
        groups.setdefault(id(x), []).append(i)
    return list(groups.values())
