"""The gradient comparison's metrics on toy dynamics whose gradients agree, and disagree."""

import numpy as np
import torch

import stl
from eval.compare_gradients import agreement


def _grad(B):
    """Gradient of G(x > 1) for x_{t+1} = x_t + B a_t, w.r.t. the actions [H, 2]."""
    a = torch.zeros(8, 2, requires_grad=True)
    x = torch.cumsum(a @ torch.as_tensor(B, dtype=torch.float32), 0)[:, 0]
    stl.parse("G(x > 1)").robustness({"x": x}, semantics="smooth", temperature=0.5).backward()
    return a.grad.numpy()


def test_agreeing_models():
    g1, g2 = _grad([[1.0], [0.5]]), _grad([[2.0], [1.0]])  # same direction, twice the gain
    r = agreement(g1, g2, dims=slice(0, 2))
    assert r["cos"] > 0.999 and r["sign_agree"] == 1.0 and abs(r["norm_ratio"] - 0.5) < 1e-6


def test_disagreeing_models():
    g1, g2 = _grad([[1.0], [0.5]]), _grad([[-1.0], [0.2]])
    r = agreement(g1, g2, dims=slice(0, 2))
    assert r["cos"] < 0 and r["sign_agree"] == 0.5
    assert np.isnan(agreement(np.zeros((8, 2)), g2, dims=slice(0, 2))["cos"])
