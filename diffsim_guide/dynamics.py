"""The dynamics interface, the seam of the project, and its registry.

Every backend predicts named signals over an action chunk, differentiably w.r.t. the
actions (torch autograd), so the STL module and the guided sampler treat them alike::

    class Dynamics(Protocol):
        horizon: int                      # steps it can predict
        signals: tuple[str, ...]          # names it can produce
        def rollout(self, start, actions: Tensor[B, H, A]) -> dict[str, Tensor[B, H]]

``start`` is whatever the backend needs to begin: the learned model takes the current
low-dim state vector; the simulator takes the full MuJoCo state of the live episode.
The returned signals cover the predicted future s_{t+1} .. s_{t+H}, not the current state.
A backend whose gradient costs extra work in the forward pass itself (the simulators estimate
their Jacobian there) sets ``gradient_in_forward = True``; the sampler then checks with a plain
rollout whether a chunk needs a gradient at all.
A new backend is one file that calls ``register``.
"""

from __future__ import annotations

from typing import Callable, Protocol, runtime_checkable

import torch

from learned_wm import WorldModel

SignalFn = Callable[[torch.Tensor], dict]  # state vectors [..., D] -> {name: [...]}


@runtime_checkable
class Dynamics(Protocol):
    horizon: int
    signals: tuple

    def rollout(self, start, actions: torch.Tensor) -> dict: ...


_REGISTRY: dict[str, Callable[..., Dynamics]] = {}


def register(name: str):
    def deco(factory):
        _REGISTRY[name] = factory
        return factory

    return deco


def available() -> tuple[str, ...]:
    return tuple(sorted(_REGISTRY))


def make_dynamics(name: str, **kwargs) -> Dynamics:
    """Build the backend called ``name`` (``learned``, ``mujoco``, ``warp``) from its arguments."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown dynamics {name!r}; available: {', '.join(available())}")
    return _REGISTRY[name](**kwargs)


class LearnedDynamics:
    """The learned world model behind the interface. ``start``: state vector [D] or [B, D]."""

    def __init__(self, model: WorldModel, signal_fn: SignalFn, signal_names):
        self.model = model.eval().requires_grad_(False)
        self.signal_fn = signal_fn
        self.signals = tuple(signal_names)
        self.horizon = model.config.horizon

    def rollout(self, start, actions: torch.Tensor) -> dict:
        start = torch.as_tensor(start, dtype=actions.dtype)
        if start.ndim == 1:
            start = start[None]
        states = self.model.rollout(start.expand(actions.shape[0], -1), actions)
        return self.signal_fn(states)


@register("learned")
def _make_learned(checkpoint=None, model: WorldModel | None = None, signal_fn: SignalFn = None, signal_names=(), **_):
    if model is None:
        if checkpoint is None:
            raise ValueError("the learned dynamics needs a world model checkpoint (--wm)")
        model = WorldModel.load(checkpoint)
    if signal_fn is None:
        raise ValueError("the learned dynamics needs the task's signal function")
    return LearnedDynamics(model, signal_fn, signal_names)
