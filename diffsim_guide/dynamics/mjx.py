"""The ``mjx`` backend: the live scene rolled out by MJX (MuJoCo XLA, JAX), its gradient by
reverse-mode automatic differentiation (the engine's adjoint), not by perturbing actions.
Needs the ``[mjx]`` extra; nothing of it is imported until the backend is built."""

from __future__ import annotations

from diffsim_guide.dynamics import register
from diffsim_guide.sim.rollout import SimDynamics
from diffsim_guide.types import SimConfig, Task

REQUIRES = "pip install -e '.[mjx]' (mujoco-mjx and JAX)"


def _check() -> None:
    import jax  # noqa: F401
    from mujoco import mjx  # noqa: F401


def _engine(scene, **options):
    from diffsim_guide.sim.mjx_engine import MjxEngine

    return MjxEngine(scene, **options)


def _make(task: Task, wm: str | None, sim: SimConfig) -> SimDynamics:
    options = {} if sim.prune_parked is None else {"prune_parked": sim.prune_parked}
    return SimDynamics("mjx", lambda scene: _engine(scene, **options), task, sim, has_adjoint=True)


register("mjx", _make, engine=_engine, requires=REQUIRES, check=_check)
