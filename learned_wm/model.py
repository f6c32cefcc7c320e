"""The MLP world model s_{t+1} = f(s_t, a_t) and its differentiable multi-step rollout.

Residual form in normalized units: ``s_{t+1}[m] = s_t[m] + dscale * MLP(norm(s_t[m]), a_t)``
over the modeled entries ``m`` of the state vector (``config.modeled``); entries that are not
modeled (derived quantities such as relative poses, or quaternions with sign flips) are held
at their start value. The normalizer and the configuration live in the checkpoint.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn


@dataclass
class WorldModelConfig:
    state_dim: int
    action_dim: int
    modeled: tuple = ()  # indices of the state entries the model predicts; () = all
    hidden: int = 512
    layers: int = 4
    horizon: int = 16  # steps the model was trained to roll out (what it can predict)

    def __post_init__(self):
        self.modeled = tuple(int(i) for i in (self.modeled or range(self.state_dim)))
        if any(not 0 <= i < self.state_dim for i in self.modeled):
            raise ValueError(f"modeled indices must lie in [0, {self.state_dim})")


class IncompatibleWorldModel(ValueError):
    """A checkpoint whose configuration differs from the one asked for."""


class WorldModel(nn.Module):
    def __init__(self, config: WorldModelConfig):
        super().__init__()
        self.config = config
        m = len(config.modeled)
        self.register_buffer("idx", torch.tensor(config.modeled, dtype=torch.long))
        self.register_buffer("s_mean", torch.zeros(m))
        self.register_buffer("s_std", torch.ones(m))
        self.register_buffer("d_std", torch.ones(m))  # scale of one-step changes
        layers, d = [], m + config.action_dim
        for _ in range(config.layers):
            layers += [nn.Linear(d, config.hidden), nn.Mish()]
            d = config.hidden
        layers.append(nn.Linear(d, m))
        self.net = nn.Sequential(*layers)
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    @torch.no_grad()
    def fit_normalizer(self, states: torch.Tensor, next_states: torch.Tensor):
        """states, next_states: [N, D] transitions."""
        s = states[:, self.idx]
        d = next_states[:, self.idx] - s
        self.s_mean.copy_(s.mean(0))
        self.s_std.copy_(s.std(0).clamp(min=1e-6))
        self.d_std.copy_(d.std(0).clamp(min=1e-6))

    def step(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """state [B, D], action [B, A] -> next state [B, D]."""
        s = state[:, self.idx]
        x = torch.cat([(s - self.s_mean) / self.s_std, action], -1)
        nxt = s + self.net(x) * self.d_std
        return state.index_copy(1, self.idx, nxt)

    def rollout(self, start: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """start [B, D], actions [B, H, A] -> predicted states s_1..s_H [B, H, D].

        Differentiable w.r.t. the actions (and the start)."""
        if actions.ndim != 3 or actions.shape[-1] != self.config.action_dim:
            raise ValueError(f"actions must be [B, H, {self.config.action_dim}], got {list(actions.shape)}")
        if start.ndim != 2 or start.shape[-1] != self.config.state_dim:
            raise ValueError(f"start must be [B, {self.config.state_dim}], got {list(start.shape)}")
        start = start.expand(actions.shape[0], -1) if start.shape[0] == 1 else start
        out, s = [], start
        for t in range(actions.shape[1]):
            s = self.step(s, actions[:, t])
            out.append(s)
        return torch.stack(out, 1)

    def normalized_error(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Per-entry squared error of modeled entries in units of the state's std: [..., m]."""
        return ((pred[..., self.idx] - target[..., self.idx]) / self.s_std) ** 2

    def save(self, path, extra: dict | None = None):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        torch.save({"kind": "world_model", "config": dataclasses.asdict(self.config), "state_dict": self.state_dict(),
                    **(extra or {})}, path)

    @classmethod
    def load(cls, path, expect: WorldModelConfig | None = None) -> "WorldModel":
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
        if ckpt.get("kind") != "world_model":
            raise IncompatibleWorldModel(f"{path} is not a world model checkpoint (kind={ckpt.get('kind')!r})")
        cfg = WorldModelConfig(**ckpt["config"])
        if expect is not None:
            diff = {f.name: (getattr(expect, f.name), getattr(cfg, f.name)) for f in dataclasses.fields(cfg)
                    if getattr(expect, f.name) != getattr(cfg, f.name)}
            if diff:
                lines = ", ".join(f"{k}: expected {a!r}, checkpoint has {b!r}" for k, (a, b) in diff.items())
                raise IncompatibleWorldModel(f"{path} was trained with another configuration: {lines}")
        wm = cls(cfg)
        wm.load_state_dict(ckpt["state_dict"])
        return wm.eval()
