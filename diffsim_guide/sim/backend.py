"""The ``mujoco`` dynamics backend: a simulator rollout behind the dynamics interface."""

from __future__ import annotations

from functools import partial

import torch

from diffsim_guide.dynamics import register
from diffsim_guide.sim.gradients import SimRollout, jacobian_fd, jacobian_smooth
from diffsim_guide.sim.mujoco_engine import MujocoEngine, Scene, SimStart


class SimDynamics:
    """``start``: a SimStart of the live episode; ``rollout`` is differentiable through the
    chosen estimator when the actions require grad, a plain batched rollout otherwise."""

    def __init__(self, scene: Scene, signal_fn, signal_names, estimator: str = "fd", step: float = 1e-2,
                 samples: int = 32, horizon: int = 16, frozen_dims=(6,), threads: int | None = None):
        if estimator not in ("fd", "smooth"):
            raise ValueError(f"estimator must be 'fd' or 'smooth', got {estimator!r}")
        self.engine = MujocoEngine(scene, threads=threads)
        self.signal_fn, self.signals, self.horizon = signal_fn, tuple(signal_names), horizon
        self.estimator, self.step, self.samples, self.frozen = estimator, step, samples, tuple(frozen_dims)

    def set_scene(self, scene: Scene):
        """A new episode may rebuild the model (robosuite's hard reset)."""
        if scene.model is not self.engine.m:
            self.engine = MujocoEngine(scene, threads=self.engine.threads)

    def states(self, start: SimStart, actions: torch.Tensor) -> torch.Tensor:
        if actions.requires_grad:
            if self.estimator == "fd":
                est = partial(jacobian_fd, self.engine, start, step=self.step, frozen=self.frozen)
            else:
                est = partial(jacobian_smooth, self.engine, start, sigma=self.step, samples=self.samples, frozen=self.frozen)
            return SimRollout.apply(actions, lambda a: est(a))
        out = self.engine.rollout(start, actions.detach().double().numpy())
        return torch.as_tensor(out, dtype=actions.dtype)

    def rollout(self, start: SimStart, actions: torch.Tensor) -> dict:
        return self.signal_fn(self.states(start, actions))


@register("mujoco")
def _make_mujoco(scene: Scene = None, signal_fn=None, signal_names=(), **options):
    if scene is None or signal_fn is None:
        raise ValueError("the mujoco dynamics needs the task's scene and signal function")
    return SimDynamics(scene, signal_fn, signal_names, **options)
