"""The ``warp`` backend: the live scene rolled out by MuJoCo Warp, on a GPU (or Warp's CPU
device). Needs the ``[warp]`` extra; nothing of it is imported until the backend is built."""

from __future__ import annotations

from diffsim_guide.dynamics import register
from diffsim_guide.sim.rollout import SimDynamics
from diffsim_guide.types import SimConfig, Task

REQUIRES = "pip install -e '.[warp]' (warp-lang and mujoco-warp), or '.[warp-diff]' for its adjoint"


def _check() -> None:
    import mujoco_warp  # noqa: F401
    import warp  # noqa: F401


def _engine(scene, **options):
    from diffsim_guide.sim.warp_engine import WarpEngine

    return WarpEngine(scene, **options)


def _make(task: Task, wm: str | None, sim: SimConfig) -> SimDynamics:
    options: dict[str, object] = {"device": sim.device} if sim.device else {}
    if sim.prune_parked is not None:
        options["prune_parked"] = sim.prune_parked
    from diffsim_guide.sim.warp_engine import differentiable

    return SimDynamics("warp", lambda scene: _engine(scene, **options), task, sim, has_adjoint=differentiable())


register("warp", _make, engine=_engine, requires=REQUIRES, check=_check)
