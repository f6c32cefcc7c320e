"""Simulator gradients w.r.t. an action chunk, by perturbing actions across batched worlds.

MuJoCo C has no reverse mode (nor has MuJoCo Warp outside its differentiable build), so the
Jacobian of the rolled out states w.r.t. the actions is estimated from extra worlds:

- ``fd``: central finite differences, 2 worlds per perturbed entry. A perturbation of the
  action at step k re-simulates only steps k..H-1, from the nominal rollout's snapshot.
- ``smooth``: the Gaussian-smoothing estimator with antithetic samples,
  J ~ 1/(2 sigma n) sum_i (S(a + sigma eps_i) - S(a - sigma eps_i)) eps_i^T: the Jacobian of the
  smoothed rollout, better behaved across contact events.

An engine with an adjoint (``Engine.adjoint``: MJX, MuJoCo Warp's differentiable build) needs no
estimate: ``SimAdjoint`` backpropagates through its own vector-Jacobian product.

Frozen dimensions (robosuite's gripper action goes through sign(): its gradient is exactly
zero) are never perturbed. ``SimRollout`` wraps the estimate in a torch.autograd.Function,
so the sampler calls ``backward()`` as for any backend.
"""

from __future__ import annotations

import numpy as np
import torch

from diffsim_guide.types import Engine, SimState


def _perturbed(actions: np.ndarray, step: float, frozen) -> tuple[list, np.ndarray]:
    """The entries (k, j) that finite differences perturb, and the chunk's 2 perturbed copies
    per entry (+step, -step), [2E, H, A]."""
    H, A = actions.shape
    entries = [(k, j) for k in range(H) for j in range(A) if j not in frozen]
    acts = np.repeat(actions[None], 2 * len(entries), 0)
    for n, (k, j) in enumerate(entries):
        acts[2 * n, k, j] += step
        acts[2 * n + 1, k, j] -= step
    return entries, acts


def _assemble(nominal: np.ndarray, out: np.ndarray, entries: list, A: int, step: float) -> np.ndarray:
    H = nominal.shape[0]
    jac = np.zeros((H, nominal.shape[-1], H, A))
    for n, (k, j) in enumerate(entries):
        jac[k:, :, k, j] = (out[2 * n, k:] - out[2 * n + 1, k:]) / (2 * step)
    return jac


def jacobian_fd(engine: Engine, start: SimState, actions: np.ndarray, step: float = 1e-2, frozen=()):
    """actions [H, A] -> (states [H, D], jacobian [H, D, H, A]) by central differences.

    An engine with ``one_batch`` (the Warp engine: a batch of worlds costs about what one does)
    rolls the nominal chunk and every perturbed one together from the first step
    (``jacobian_fd_batch``); otherwise the nominal rollout comes first and each perturbation
    re-simulates from its step."""
    if engine.one_batch:
        states, jac = jacobian_fd_batch(engine, [start], actions[None], step, frozen)
        return states[0], jac[0]
    entries, acts = _perturbed(actions, step, frozen)
    nominal, snaps = engine.rollout(start, actions[None], snapshots=True)
    t0 = np.repeat([k for k, _ in entries], 2)
    out = engine.rollout([snaps[k] for k in t0], acts, t0=t0)
    return nominal[0], _assemble(nominal[0], out, entries, actions.shape[1], step)


def jacobian_fd_batch(engine: Engine, starts: list, actions: np.ndarray, step: float = 1e-2, frozen=(),
                      postures=None):
    """Central differences of many chunks, each from its own start, in one batch of worlds of a
    ``one_batch`` engine (lockstep evaluation: the gradients of every episode at once).

    starts: one SimState per chunk; actions [R, H, A]; postures [R, 7] or None (see
    ``WarpEngine.rollout``). Returns (states [R, H, D], jacobians [R, H, D, H, A]); chunk r's
    equal ``jacobian_fd(engine, starts[r], actions[r])`` up to the engine's own run-to-run
    differences."""
    R, H, A = actions.shape
    per = []
    for a in actions:
        entries, acts = _perturbed(a, step, frozen)
        per.append(np.concatenate([a[None], acts]))
    W = per[0].shape[0]  # worlds per chunk: the nominal and 2 per entry
    world_starts = [s for s in starts for _ in range(W)]
    repeated = None if postures is None else np.repeat(np.asarray(postures), W, 0)
    out = engine.rollout(world_starts, np.concatenate(per), postures=repeated).reshape(R, W, H, -1)
    jac = np.stack([_assemble(out[r, 0], out[r, 1:], entries, A, step) for r in range(R)])
    return out[:, 0], jac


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
        """``estimate(actions [B, H, A]) -> (states [B, H, D], jacobians [B, H, D, H, A])``
        (``per_row`` builds one from an estimator of one chunk)."""
        states, jacs = estimate(actions.detach().double().numpy())
        ctx.save_for_backward(torch.as_tensor(jacs, dtype=actions.dtype))
        return torch.as_tensor(states, dtype=actions.dtype)

    @staticmethod
    def backward(ctx, grad_states):  # [B, H, D]
        (jac,) = ctx.saved_tensors  # [B, H, D, H, A]
        return torch.einsum("bhd,bhdka->bka", grad_states, jac), None


class SimAdjoint(torch.autograd.Function):
    """states = rollout(actions) with an engine's own vector-Jacobian product as its backward,
    for engines with an adjoint (reverse-mode automatic differentiation), where nothing is
    estimated."""

    @staticmethod
    def forward(ctx, actions: torch.Tensor, adjoint):
        """``adjoint(a [B, H, A]) -> (states [B, H, D], pullback)`` with ``pullback(g [B, H, D])
        -> [B, H, A]`` (``Engine.adjoint`` over the batch's starts)."""
        states, ctx.pullback = adjoint(actions.detach().double().numpy())
        ctx.dtype = actions.dtype
        return torch.as_tensor(states, dtype=actions.dtype)

    @staticmethod
    def backward(ctx, grad_states):  # [B, H, D]
        g = ctx.pullback(grad_states.detach().double().numpy())
        return torch.as_tensor(g, dtype=ctx.dtype), None


def per_row(estimators):
    """A batch estimate from one chunk's estimator ``f(a [H, A]) -> (states, jacobian)``, or
    from a list of one per row."""
    def estimate(actions: np.ndarray):
        out = [(estimators[i] if isinstance(estimators, list) else estimators)(a) for i, a in enumerate(actions)]
        return np.stack([s for s, _ in out]), np.stack([j for _, j in out])

    return estimate
