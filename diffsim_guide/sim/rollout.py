"""The simulator behind the ``Dynamics`` protocol: a batched rollout of the live scene, with
its Jacobian estimated by perturbing actions (``gradients.py``).

The ``mujoco`` and ``warp`` backends (``diffsim_guide/dynamics/``) are this class over
different engines; the gradient estimators and everything above them are shared."""

from __future__ import annotations

from functools import partial
from typing import Callable, NamedTuple

import numpy as np

import torch

from diffsim_guide.sim.gradients import SimRollout, jacobian_fd, jacobian_smooth
from diffsim_guide.types import Engine, Scene, SimConfig, SimState, Task, TaskEnv


class SimStart(NamedTuple):
    """What ``SimDynamics.start`` returns: the live episode's state and the engine of its scene."""

    state: SimState
    engine: Engine


class SimDynamics:
    """``start``: the live episode's SimState with its engine; ``rollout`` is differentiable
    through the chosen estimator when the actions require grad, a plain batched rollout
    otherwise. Several live episodes (lockstep) each keep their own engine, made for their
    environment's scene."""

    gradient_in_forward = True  # the Jacobian is estimated in the forward pass: check margins without grad

    def __init__(self, name: str, make_engine: Callable[[Scene], Engine], task: Task, sim: SimConfig, horizon: int = 16):
        self.name = name
        self._make_engine = make_engine
        self._engines: dict[int, Engine] = {}  # id(env) -> the engine of its scene
        self.engine: Engine | None = None  # the engine of the episode begun last
        self.task, self.sim = task, sim
        self.signals = tuple(s.name for s in task.signal_table)
        self.horizon = horizon
        self.frozen = tuple(task.frozen_action_dims)

    def begin_episode(self, env: TaskEnv) -> None:
        """The episode's scene, once: a new engine when the model was rebuilt (robosuite's hard
        reset), else the same engine with the episode's controller parameters."""
        scene = env.scene()
        engine = self._engines.get(id(env))
        if engine is None or scene.model is not engine.scene.model:
            engine = self._make_engine(scene)
        else:
            engine.set_scene(scene)
        self._engines[id(env)] = self.engine = engine

    def start(self, env: TaskEnv) -> SimStart:
        if id(env) not in self._engines:
            raise RuntimeError("begin_episode(env) must be called before the first rollout")
        return SimStart(env.get_state(), self._engines[id(env)])

    def states(self, start: SimStart | list, actions: torch.Tensor) -> torch.Tensor:
        """actions [B, H, A] -> states [B, H, D]; ``start`` one for every row or a list of one per row."""
        starts = start if isinstance(start, list) else [start] * actions.shape[0]
        if actions.requires_grad:  # one estimate per row, from its own start
            if self.sim.estimator == "fd":
                est = [partial(jacobian_fd, s.engine, s.state, step=self.sim.step, frozen=self.frozen) for s in starts]
            else:
                est = [partial(jacobian_smooth, s.engine, s.state, sigma=self.sim.step, samples=self.sim.samples,
                               frozen=self.frozen) for s in starts]
            return SimRollout.apply(actions, est)
        a = actions.detach().double().numpy()
        out = np.empty((*a.shape[:2], self.task.state_dim))
        for rows in _groups(starts):  # the rows of one episode in one batch of its engine
            out[rows] = starts[rows[0]].engine.rollout(starts[rows[0]].state, a[rows])
        return torch.as_tensor(out, dtype=actions.dtype)

    def rollout(self, start: SimStart | list, actions: torch.Tensor) -> dict:
        states = self.states(start, actions)
        starts = start if isinstance(start, list) else [start]
        if any(s.state.vector is None for s in starts):
            return self.task.signals(states)
        prev = torch.stack([torch.as_tensor(s.state.vector, dtype=states.dtype) for s in starts])
        return self.task.signals(states, prev=prev if len(starts) > 1 else prev[0])


def _groups(starts: list) -> list[list[int]]:
    """Row indices grouped by start object, in order of first appearance."""
    groups: dict[int, list[int]] = {}
    for i, s in enumerate(starts):
        groups.setdefault(id(s), []).append(i)
    return list(groups.values())
