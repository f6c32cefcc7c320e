"""The ``mujoco`` backend: the live scene rolled out by MuJoCo's C engine on the CPU."""

from __future__ import annotations

from diffsim_guide.dynamics import register
from diffsim_guide.sim.mujoco_engine import MujocoEngine
from diffsim_guide.sim.rollout import SimDynamics
from diffsim_guide.types import EvalConfig, Task


def _make(task: Task, config: EvalConfig) -> SimDynamics:
    options = {"threads": config.sim.threads}
    if config.sim.prune_parked is not None:
        options["prune_parked"] = config.sim.prune_parked
    return SimDynamics("mujoco", lambda scene: MujocoEngine(scene, **options), task, config.sim)


register("mujoco", _make, engine=MujocoEngine)
