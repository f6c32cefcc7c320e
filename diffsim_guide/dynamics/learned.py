"""The ``learned`` backend: the MLP world model behind the ``Dynamics`` protocol.

``start``: the live episode's state vector [D] (or [B, D], or a list of one [D] per row); the
prediction goes through the task's signal function, as every backend's does."""

from __future__ import annotations

import torch

from diffsim_guide.checkpoint import load_world_model
from diffsim_guide.dynamics import register
from diffsim_guide.types import Task, TaskEnv
from learned_wm import WorldModel


class LearnedDynamics:
    name = "learned"
    gradient_in_forward = False  # autograd through the model: the gradient costs one backward pass

    def __init__(self, model: WorldModel, task: Task):
        self.model = model.eval().requires_grad_(False)
        self.task = task
        self.signals = tuple(s.name for s in task.signal_table)
        self.horizon = model.config.horizon

    def begin_episode(self, env: TaskEnv) -> None:
        pass  # the model needs nothing of an episode beyond its state

    def start(self, env: TaskEnv) -> torch.Tensor:
        return torch.as_tensor(env.state(), dtype=torch.float32)

    def rollout(self, start, actions: torch.Tensor) -> dict:
        if isinstance(start, list):  # one per row: a batch of several episodes
            start = torch.stack([torch.as_tensor(s) for s in start])
        start = torch.as_tensor(start, dtype=actions.dtype)
        if start.ndim == 1:
            start = start[None]
        start = start.expand(actions.shape[0], -1)
        return self.task.signals(self.model.rollout(start, actions), prev=start)


def _make(task: Task, wm: str | None, sim=None) -> LearnedDynamics:
    if not wm:
        raise ValueError("the learned dynamics needs a world model checkpoint (--wm)")
    return LearnedDynamics(load_world_model(wm, state_dim=task.state_dim, action_dim=task.action_dim), task)


register("learned", _make)
