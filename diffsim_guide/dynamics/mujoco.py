"""The ``mujoco`` backend: the live scene rolled out by MuJoCo's C engine on the CPU."""

from __future__ import annotations

from diffsim_guide.dynamics import register
from diffsim_guide.sim.mujoco_engine import MujocoEngine
from diffsim_guide.sim.rollout import SimDynamics
from diffsim_guide.types import SimConfig, Task


def _make(task: Task, wm: str | None, sim: SimConfig) -> SimDynamics:
    prune = {} if sim.prune_parked is None else {"prune_parked": sim.prune_parked}
    return SimDynamics("mujoco", lambda scene: MujocoEngine(scene, threads=sim.threads, **prune), task, sim)


register("mujoco", _make, engine=MujocoEngine)
