"""The Can task's dynamics backends: the library's backends, given the task's data.

Each returned backend has ``start_from(env)``, the start it needs from a live episode: the
state vector for the learned model, the full MuJoCo state for the simulator.
"""

from __future__ import annotations

import torch

from diffsim_guide.dynamics import make_dynamics
from eval.signals import SIGNALS, can_signals


class CanBackend:
    def __init__(self, dynamics, start_fn):
        self.dynamics = dynamics
        self.start_from = start_fn
        self.horizon = dynamics.horizon
        self.signals = dynamics.signals

    def rollout(self, start, actions):
        return self.dynamics.rollout(start, actions)


def make_can_dynamics(name: str, wm_path=None, env=None, **options) -> CanBackend:
    if name == "learned":
        d = make_dynamics("learned", checkpoint=wm_path, signal_fn=can_signals, signal_names=SIGNALS)
        return CanBackend(d, lambda env: torch.as_tensor(env.state(), dtype=torch.float32))
    raise ValueError(f"unknown dynamics {name!r} for the Can task; available: learned")
