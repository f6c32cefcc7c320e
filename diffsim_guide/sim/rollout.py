"""The simulator behind the ``Dynamics`` protocol: a batched rollout of the live scene, with
its Jacobian estimated by perturbing actions (``gradients.py``).

The ``mujoco`` and ``warp`` backends (``diffsim_guide/dynamics/``) are this class over
different engines; the gradient estimators and everything above them are shared."""

from __future__ import annotations

from functools import partial
from typing import Callable

import torch

from diffsim_guide.sim.gradients import SimRollout, jacobian_fd, jacobian_smooth
from diffsim_guide.types import Engine, Scene, SimConfig, SimState, Task, TaskEnv


class SimDynamics:
    """``start``: the live episode's SimState; ``rollout`` is differentiable through the chosen
    estimator when the actions require grad, a plain batched rollout otherwise."""

    gradient_in_forward = True  # the Jacobian is estimated in the forward pass: check margins without grad

    def __init__(self, name: str, make_engine: Callable[[Scene], Engine], task: Task, sim: SimConfig, horizon: int = 16):
        self.name = name
        self._make_engine = make_engine
        self.engine: Engine | None = None
        self.task, self.sim = task, sim
        self.signals = tuple(s.name for s in task.signal_table)
        self.horizon = horizon
        self.frozen = tuple(task.frozen_action_dims)

    def begin_episode(self, env: TaskEnv) -> None:
        """The episode's scene, once: a new engine when the model was rebuilt (robosuite's hard
        reset), else the same engine with the episode's controller parameters."""
        scene = env.scene()
        if self.engine is None or scene.model is not self.engine.scene.model:
            self.engine = self._make_engine(scene)
        else:
            self.engine.set_scene(scene)

    def start(self, env: TaskEnv) -> SimState:
        return env.get_state()

    def states(self, start: SimState, actions: torch.Tensor) -> torch.Tensor:
        """actions [B, H, A] -> states [B, H, D]."""
        if self.engine is None:
            raise RuntimeError("begin_episode(env) must be called before the first rollout")
        if actions.requires_grad:
            if self.sim.estimator == "fd":
                est = partial(jacobian_fd, self.engine, start, step=self.sim.step, frozen=self.frozen)
            else:
                est = partial(jacobian_smooth, self.engine, start, sigma=self.sim.step, samples=self.sim.samples,
                              frozen=self.frozen)
            return SimRollout.apply(actions, est)
        out = self.engine.rollout(start, actions.detach().double().numpy())
        return torch.as_tensor(out, dtype=actions.dtype)

    def rollout(self, start: SimState, actions: torch.Tensor) -> dict:
        states = self.states(start, actions)
        prev = None if start.vector is None else torch.as_tensor(start.vector, dtype=states.dtype)
        return self.task.signals(states, prev=prev)
