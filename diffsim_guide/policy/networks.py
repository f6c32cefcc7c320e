"""Denoisers eps_theta(a^k, k, cond): a FiLM-conditioned 1-D temporal U-Net (as in Diffusion
Policy's ConditionalUnet1D) and a small MLP.

Shapes: ``sample: [B, H, A]`` (horizon H, action dim A), ``timestep: [B]`` or scalar,
``cond: [B, C]`` (the flattened observation history). Output ``[B, H, A]``.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SinusoidalPosEmb(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freq = torch.exp(torch.arange(half, device=t.device) * -(math.log(10000) / (half - 1)))
        x = t.float()[:, None] * freq[None]
        return torch.cat([x.sin(), x.cos()], -1)


def _timesteps(timestep, batch: int, device) -> torch.Tensor:
    t = torch.as_tensor(timestep, device=device)
    return t.expand(batch) if t.ndim == 0 else t


class Conv1dBlock(nn.Module):
    def __init__(self, cin: int, cout: int, kernel: int, groups: int):
        super().__init__()
        self.block = nn.Sequential(nn.Conv1d(cin, cout, kernel, padding=kernel // 2), nn.GroupNorm(groups, cout), nn.Mish())

    def forward(self, x):
        return self.block(x)


class CondResBlock1D(nn.Module):
    """Two conv blocks; the condition sets a per-channel scale and bias (FiLM) between them."""

    def __init__(self, cin: int, cout: int, cond_dim: int, kernel: int, groups: int):
        super().__init__()
        self.blocks = nn.ModuleList([Conv1dBlock(cin, cout, kernel, groups), Conv1dBlock(cout, cout, kernel, groups)])
        self.cout = cout
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * cout))
        self.residual = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x, cond):  # x: [B, C, H]
        out = self.blocks[0](x)
        scale, bias = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        out = scale * out + bias
        return self.blocks[1](out) + self.residual(x)


class ConditionalUnet1D(nn.Module):
    def __init__(self, action_dim: int, cond_dim: int, down_dims=(64, 128, 256), step_embed_dim: int = 64,
                 kernel_size: int = 5, n_groups: int = 8):
        super().__init__()
        self.step_emb = nn.Sequential(SinusoidalPosEmb(step_embed_dim), nn.Linear(step_embed_dim, 4 * step_embed_dim),
                                      nn.Mish(), nn.Linear(4 * step_embed_dim, step_embed_dim))
        cdim = step_embed_dim + cond_dim
        dims = [action_dim, *down_dims]
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
            last = i == len(down_dims) - 1
            self.down.append(nn.ModuleList([
                CondResBlock1D(a, b, cdim, kernel_size, n_groups),
                CondResBlock1D(b, b, cdim, kernel_size, n_groups),
                nn.Conv1d(b, b, 3, 2, 1) if not last else nn.Identity(),
            ]))
        mid = down_dims[-1]
        self.mid = nn.ModuleList([CondResBlock1D(mid, mid, cdim, kernel_size, n_groups) for _ in range(2)])
        self.up = nn.ModuleList()
        rev = list(reversed(down_dims))
        for i, (a, b) in enumerate(zip(rev[:-1], rev[1:])):
            self.up.append(nn.ModuleList([
                CondResBlock1D(2 * a, b, cdim, kernel_size, n_groups),
                CondResBlock1D(b, b, cdim, kernel_size, n_groups),
                nn.ConvTranspose1d(b, b, 4, 2, 1),
            ]))
        self.final = nn.Sequential(Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups), nn.Conv1d(down_dims[0], action_dim, 1))

    def forward(self, sample: torch.Tensor, timestep, cond: torch.Tensor) -> torch.Tensor:
        x = sample.transpose(1, 2)  # [B, A, H]
        c = torch.cat([self.step_emb(_timesteps(timestep, x.shape[0], x.device)), cond], -1)
        skips = []
        for r1, r2, down in map(_blocks, self.down):
            x = r2(r1(x, c), c)
            skips.append(x)
            x = down(x)
        for m in self.mid:
            x = m(x, c)
        for r1, r2, up in map(_blocks, self.up):
            x = torch.cat([x, skips.pop()], 1)
            x = up(r2(r1(x, c), c))
        return self.final(x).transpose(1, 2)


class MLPDenoiser(nn.Module):
    """Flattens the chunk; concatenates step embedding and condition; residual MLP."""

    def __init__(self, action_dim: int, horizon: int, cond_dim: int, hidden: int = 512, layers: int = 4, step_embed_dim: int = 64):
        super().__init__()
        self.horizon, self.action_dim = horizon, action_dim
        self.step_emb = nn.Sequential(SinusoidalPosEmb(step_embed_dim), nn.Linear(step_embed_dim, step_embed_dim), nn.Mish())
        self.inp = nn.Linear(horizon * action_dim + step_embed_dim + cond_dim, hidden)
        self.blocks = nn.ModuleList([nn.Sequential(nn.LayerNorm(hidden), nn.Linear(hidden, hidden), nn.Mish()) for _ in range(layers)])
        self.out = nn.Linear(hidden, horizon * action_dim)

    def forward(self, sample: torch.Tensor, timestep, cond: torch.Tensor) -> torch.Tensor:
        B = sample.shape[0]
        h = self.inp(torch.cat([sample.reshape(B, -1), self.step_emb(_timesteps(timestep, B, sample.device)), cond], -1))
        for blk in self.blocks:
            h = h + blk(h)
        return self.out(h).reshape(B, self.horizon, self.action_dim)


def _blocks(level: nn.Module) -> tuple[nn.Module, ...]:
    """One U-Net level's modules (an ``nn.ModuleList``: two residual blocks and a resampling)."""
    assert isinstance(level, nn.ModuleList)
    return tuple(level)
