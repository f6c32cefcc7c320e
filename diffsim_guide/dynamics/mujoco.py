"""The ``mujoco`` backend: the live scene rolled out by MuJoCo's C engine on the CPU."""

from __future__ import annotations

from diffsim_guide.dynamics import register
from diffsim_guide.sim.mujoco_engine import MujocoEngine
from diffsim_guide.sim.rollout import SimDynamics
from diffsim_guide.types import EvalConfig, Task


def _make(task: Task, config: EvalConfig) -> SimDynamics:
    return SimDynamics("mujoco", lambda scene: MujocoEngine(scene, threads=config.sim.threads), task, config.sim)


register("mujoco", _make, engine=MujocoEngine)
