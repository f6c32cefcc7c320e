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
        self.gradient_in_forward = getattr(dynamics, "gradient_in_forward", False)

    def rollout(self, start, actions):
        return self.dynamics.rollout(start, actions)


def make_can_dynamics(name: str, wm_path=None, env=None, **options) -> CanBackend:
    """``learned`` (the world model at ``wm_path``), or ``mujoco`` / ``warp`` (the live scene of
    ``env`` in MuJoCo C or MuJoCo Warp; options: estimator 'fd'|'smooth', step, samples, threads)."""
    if name == "learned":
        d = make_dynamics("learned", checkpoint=wm_path, signal_fn=can_signals, signal_names=SIGNALS)
        return CanBackend(d, lambda env: torch.as_tensor(env.state(), dtype=torch.float32))
    if name in ("mujoco", "warp"):
        import diffsim_guide.sim.backend  # noqa: F401  (registers the backends)
        from eval.scene import export_scene, sim_start

        d = make_dynamics(name, scene=export_scene(env), signal_fn=can_signals, signal_names=SIGNALS, **options)

        def start(env):
            d.set_scene(export_scene(env))
            return sim_start(env)

        return CanBackend(d, start)
    raise ValueError(f"unknown dynamics {name!r} for the Can task; available: learned, mujoco, warp")
