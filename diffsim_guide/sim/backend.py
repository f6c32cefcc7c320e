"""The ``mujoco`` and ``warp`` dynamics backends: a simulator rollout behind the dynamics interface.

They differ only in the engine that steps the batch of worlds (MuJoCo C on the CPU, MuJoCo Warp
on a GPU); the gradient estimators and everything above them are shared."""

from __future__ import annotations

from functools import partial

import torch

from diffsim_guide.dynamics import register
from diffsim_guide.sim.gradients import SimRollout, jacobian_fd, jacobian_smooth
from diffsim_guide.sim.mujoco_engine import MujocoEngine, Scene, SimStart


def make_engine(name: str, scene: Scene, **options):
    """``mujoco`` (MuJoCo C, threads) or ``warp`` (MuJoCo Warp; device, nconmax, njmax, graph)."""
    if name == "mujoco":
        return MujocoEngine(scene, **options)
    if name == "warp":
        from diffsim_guide.sim.warp_engine import WarpEngine

        return WarpEngine(scene, **options)
    raise ValueError(f"unknown simulator engine {name!r}: use 'mujoco' or 'warp'")


class SimDynamics:
    """``start``: a SimStart of the live episode; ``rollout`` is differentiable through the
    chosen estimator when the actions require grad, a plain batched rollout otherwise."""

    gradient_in_forward = True  # the Jacobian is estimated in the forward pass: check margins without grad

    def __init__(self, scene: Scene, signal_fn, signal_names, estimator: str = "fd", step: float = 1e-2,
                 samples: int = 32, horizon: int = 16, frozen_dims=(6,), threads: int | None = None,
                 engine: str = "mujoco"):
        if estimator not in ("fd", "smooth"):
            raise ValueError(f"estimator must be 'fd' or 'smooth', got {estimator!r}")
        self.engine_name, self.threads = engine, threads
        self.engine = make_engine(engine, scene, threads=threads)
        self.signal_fn, self.signals, self.horizon = signal_fn, tuple(signal_names), horizon
        self.estimator, self.step, self.samples, self.frozen = estimator, step, samples, tuple(frozen_dims)

    def set_scene(self, scene: Scene):
        """A new episode may rebuild the model (robosuite's hard reset)."""
        if scene.model is not self.engine.m:
            self.engine = make_engine(self.engine_name, scene, threads=self.threads)
        else:
            self.engine.set_scene(scene)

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


@register("warp")
def _make_warp(scene: Scene = None, signal_fn=None, signal_names=(), **options):
    if scene is None or signal_fn is None:
        raise ValueError("the warp dynamics needs the task's scene and signal function")
    return SimDynamics(scene, signal_fn, signal_names, engine="warp", **options)
