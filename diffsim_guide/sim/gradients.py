"""Simulator gradients w.r.t. an action chunk, by perturbing actions across batched worlds.

MuJoCo Warp has no adjoint kernels and MuJoCo C none at all, so the Jacobian of the rolled
out states w.r.t. the actions is estimated from extra worlds:

- ``fd``: central finite differences, 2 worlds per perturbed entry. A perturbation of the
  action at step k re-simulates only steps k..H-1, from the nominal rollout's snapshot.
- ``smooth``: the Gaussian-smoothing estimator with antithetic samples,
  J ~ 1/(2 sigma n) sum_i (S(a + sigma eps_i) - S(a - sigma eps_i)) eps_i^T: the Jacobian of the
  smoothed rollout, better behaved across contact events.

Frozen dimensions (robosuite's gripper action goes through sign(): its gradient is exactly
zero) are never perturbed. ``SimRollout`` wraps the estimate in a torch.autograd.Function,
so the sampler calls ``backward()`` as for any backend.
"""

from __future__ import annotations

import numpy as np
import torch

from diffsim_guide.types import Engine, SimState


def jacobian_fd(engine: Engine, start: SimState, actions: np.ndarray, step: float = 1e-2, frozen=()):
    """actions [H, A] -> (states [H, D], jacobian [H, D, H, A]) by central differences.

    An engine with ``one_batch`` (the Warp engine: a batch of worlds costs about what one does)
    rolls the nominal chunk and every perturbed one together from the first step; otherwise
    the nominal rollout comes first and each perturbation re-simulates from its step."""
    H, A = actions.shape
    dims = [j for j in range(A) if j not in frozen]
    entries = [(k, j) for k in range(H) for j in dims]
    acts = np.repeat(actions[None], 2 * len(entries), 0)
    for n, (k, j) in enumerate(entries):
        acts[2 * n, k, j] += step
        acts[2 * n + 1, k, j] -= step
    if engine.one_batch:
        out = engine.rollout(start, np.concatenate([actions[None], acts]))
        nominal, out = out[0], out[1:]
    else:
        nominal, snaps = engine.rollout(start, actions[None], snapshots=True)
        t0 = np.repeat([k for k, _ in entries], 2)
        out = engine.rollout([snaps[k] for k in t0], acts, t0=t0)
        nominal = nominal[0]
    jac = np.zeros((H, nominal.shape[-1], H, A))
    for n, (k, j) in enumerate(entries):
        jac[k:, :, k, j] = (out[2 * n, k:] - out[2 * n + 1, k:]) / (2 * step)
    return nominal, jac


def jacobian_smooth(engine: Engine, start: SimState, actions: np.ndarray, sigma: float = 1e-2, samples: int = 32,
                    frozen=(), seed: int = 0):
    """actions [H, A] -> (states [H, D], jacobian [H, D, H, A]), antithetic Gaussian smoothing."""
    H, A = actions.shape
    rng = np.random.default_rng(seed)
    eps = rng.standard_normal((samples, H, A))
    eps[..., list(frozen)] = 0.0
    acts = np.concatenate([actions[None], actions[None] + sigma * eps, actions[None] - sigma * eps])
    out = engine.rollout(start, acts)
    plus, minus = out[1:1 + samples], out[1 + samples:]
    jac = np.einsum("nhd,nka->hdka", plus - minus, eps) / (2 * sigma * samples)
    return out[0], jac


class SimRollout(torch.autograd.Function):
    """states = rollout(actions) with the simulator's estimated Jacobian as its backward."""

    @staticmethod
    def forward(ctx, actions: torch.Tensor, estimate):
        """``estimate(a [H, A]) -> (states, jacobian)``, or a list of one per row."""
        states, jacs = [], []
        for i, a in enumerate(actions.detach().double().numpy()):  # [H, A] per chunk
            s, j = (estimate[i] if isinstance(estimate, list) else estimate)(a)
            states.append(s)
            jacs.append(j)
        ctx.save_for_backward(torch.as_tensor(np.stack(jacs), dtype=actions.dtype))
        return torch.as_tensor(np.stack(states), dtype=actions.dtype)

    @staticmethod
    def backward(ctx, grad_states):  # [B, H, D]
        (jac,) = ctx.saved_tensors  # [B, H, D, H, A]
        return torch.einsum("bhd,bhdka->bka", grad_states, jac), None
