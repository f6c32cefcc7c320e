"""Per-dimension min-max normalization to [-1, 1], stored inside the policy's state dict."""

from __future__ import annotations

import torch
from torch import nn


class MinMaxNormalizer(nn.Module):
    """``normalize(x) = (x - center) / half_range``; dimensions with a tiny range pass through
    centered (``half_range`` = 1)."""

    center: torch.Tensor  # buffers (register_buffer), typed for the checker
    half_range: torch.Tensor

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("center", torch.zeros(dim))
        self.register_buffer("half_range", torch.ones(dim))

    @torch.no_grad()
    def fit(self, data: torch.Tensor, eps: float = 1e-4) -> "MinMaxNormalizer":
        """data: [N, dim]."""
        lo, hi = data.amin(0), data.amax(0)
        half = (hi - lo) / 2
        self.center.copy_((hi + lo) / 2)
        self.half_range.copy_(torch.where(half < eps, torch.ones_like(half), half))
        return self

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.center) / self.half_range

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.half_range + self.center
