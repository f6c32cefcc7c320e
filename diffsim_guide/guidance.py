"""STL-guided sampling and the baselines, over any dynamics backend.

At reverse step k the sampler adds the gradient of the objective to the step's mean::

    a^{k-1} = mean_theta(a^k, s_t, k) + scale * grad_{a^k} J(phi, a^k, s_t) + std_k * eps
    J(phi, a, s_t) = rho_phi( f(s_t, a)_{1..h} )

then takes a few plain gradient-ascent steps on J from the final chunk a^0. The gradient is
taken in the policy's normalized action space; robustness is counted in the signals' typical
scales and every step has one norm (``GuidanceConfig``: the same wish in any unit is guided
alike). The guided chunk is executed only where its predicted robustness beats the chunk the
policy samples from the same noise (``decline``: guidance does no harm where it cannot help).
With ``anchor="episode"`` time 0 of the formula is the episode's first step: J is taken over
the executed states followed by the prediction. ``target="sample"`` rolls the dynamics over
the current noisy chunk a^k (the paper's formulation); ``target="pred_x0"`` (the default)
over the predicted clean chunk, with the denoiser's Jacobian taken as identity, and
``margin`` leaves chunks alone whose predicted robustness already exceeds it. On the Can task
the noisy-chunk variant perturbed grasps and approaches (the learned model's gradients at
noise-like chunks are out of its data) and lost episodes; see RESULTS.md.

Baselines on the same policy: ``base`` (no guidance) and ``rank`` (draw N chunks, keep the one
with the highest robustness under the same dynamics and formula).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass
from typing import NamedTuple

import torch

import stl
from diffsim_guide.policy import DiffusionPolicy, StepInfo
from diffsim_guide.types import Dynamics, GuidanceConfig

log = logging.getLogger(__name__)


@dataclass
class ChunkRecord:
    """What one chunk of one method cost and achieved (robustness under the guiding dynamics)."""

    rho_first: float = math.nan  # J of the policy's own chunk (rank: of its first draw)
    rho_denoised: float = math.nan  # J of a^0 before the final ascent steps
    rho_final: float = math.nan  # J of the returned chunk
    chunk_ms: float = 0.0
    guidance_ms: float = 0.0
    skipped_nonfinite: int = 0
    guided_steps: int = 0
    declined: bool = False  # the guided chunk did not beat the policy's own, which was executed

    def as_dict(self) -> dict:
        return asdict(self)


def check_formula(formula: stl.Formula, dynamics: Dynamics, horizon: int, truncate: bool) -> None:
    """Refuse formulas the backend cannot evaluate: unknown signals, too long a horizon
    (``truncate``: windows past the prediction are cut, as with ``anchor="episode"``)."""
    missing = sorted(formula.signals - set(dynamics.signals))
    if missing:
        raise stl.MissingSignalError(missing, list(dynamics.signals))
    if horizon > dynamics.horizon:
        raise stl.HorizonError(f"guidance horizon {horizon} exceeds what the dynamics can predict ({dynamics.horizon})")
    if formula.bounded_horizon > horizon - 1 and not truncate:
        raise stl.HorizonError(
            f"formula needs {formula.bounded_horizon} steps of future but the prediction has {horizon} steps; "
            "shorten the formula or pass truncate (--truncate) to cut its windows")


class Objective:
    """J(a) = robustness of the formula over the dynamics' prediction from ``start`` (after
    ``history``, the executed signals, with ``anchor="episode"``).

    ``scales``: the signals' typical scales (the task's signal table); with
    ``cfg.normalize`` robustness is counted in them (``stl.normalize``); None: every scale is 1,
    robustness in the formula's own units."""

    def __init__(self, policy: DiffusionPolicy, dynamics: Dynamics, formula: stl.Formula, cfg: GuidanceConfig,
                 scales: dict | None = None):
        self.policy, self.dynamics, self.cfg = policy, dynamics, cfg
        self.formula = stl.normalize(formula, scales) if cfg.normalize and scales else formula
        self.horizon = min(cfg.horizon or dynamics.horizon, policy.config.horizon)
        check_formula(formula, dynamics, self.horizon, cfg.truncate or cfg.anchor == "episode")

    def signals(self, start, a_norm: torch.Tensor, history: dict | None = None) -> dict:
        """a_norm: [B, H, A] normalized actions -> the formula's signals over the prediction,
        after ``history`` ({name: [T]}, the executed trace) when given."""
        actions = self.policy.action_normalizer.unnormalize(a_norm)[:, : self.horizon]
        sig = self.dynamics.rollout(start, actions)
        if history is None:
            return {k: sig[k] for k in self.formula.signals}
        B = a_norm.shape[0]
        return {k: torch.cat([torch.as_tensor(history[k], dtype=sig[k].dtype).expand(B, -1), sig[k]], -1)
                for k in self.formula.signals}

    def robustness(self, signals: dict, semantics: str | None = None) -> torch.Tensor:
        """J of signals ``{name: [B, T]}``. With ``anchor="episode"`` and the optimistic future,
        the trace is padded (with its last value) to cover the formula's windows, and the
        padding is the unknown future (``Formula.robustness(known=T)``)."""
        known = None
        if self.cfg.anchor == "episode" and self.cfg.future == "optimistic":
            known = next(iter(signals.values())).shape[-1]
            pad = max(1, self.formula.bounded_horizon + 1 - known)
            signals = {k: torch.cat([v, v[..., -1:].expand(*v.shape[:-1], pad)], -1) for k, v in signals.items()}
        return self.formula.robustness(signals, semantics=semantics or self.cfg.semantics,
                                       temperature=self.cfg.temperature, bounds="weak", known=known)

    def __call__(self, start, a_norm: torch.Tensor, semantics: str | None = None, history: dict | None = None) -> torch.Tensor:
        """a_norm: [B, H, A] normalized actions -> J [B]."""
        return self.robustness(self.signals(start, a_norm, history), semantics)

    def grad(self, start, a_norm: torch.Tensor, history: dict | None = None) -> "Gradient":
        """dJ/da (clipped, or None if non-finite), J, and the exact robustness of the same
        prediction. With a margin, chunks already above it get a zero gradient and no backward
        pass. A backend that estimates its Jacobian in the forward pass (``gradient_in_forward``:
        the simulators) first checks the margin with one plain rollout; the others check it on
        the differentiable forward pass itself."""
        margin = self.cfg.margin
        if margin is not None and self.dynamics.gradient_in_forward:
            with torch.no_grad():
                sig = self.signals(start, a_norm, history)
                J = self.robustness(sig)
            if bool(torch.all(J >= margin)):
                return Gradient(torch.zeros_like(a_norm), J, self.robustness(sig, "exact"))
        a = a_norm.detach().clone().requires_grad_(True)
        with torch.enable_grad():
            sig = self.signals(start, a, history)
            J = self.robustness(sig)
            with torch.no_grad():
                J_exact = self.robustness(sig, "exact")
            if margin is not None and bool(torch.all(J >= margin)):
                return Gradient(torch.zeros_like(a_norm), J.detach(), J_exact)
            (g,) = torch.autograd.grad(J.sum(), a)
        J = J.detach()
        if not torch.isfinite(g).all():
            return Gradient(None, J, J_exact)
        if self.cfg.frozen_dims:
            g[..., list(self.cfg.frozen_dims)] = 0.0
        if margin is not None:
            g = g * (J < margin)[:, None, None]
        if self.cfg.clip is not None:
            norm = g.flatten(1).norm(dim=1)[:, None, None]
            ratio = self.cfg.clip / norm.clamp(min=1e-30)
            g = g * (torch.where(norm > 1e-12, ratio, 0.0) if self.cfg.unit_step else torch.clamp(ratio, max=1.0))
        return Gradient(g, J, J_exact)


class Gradient(NamedTuple):
    """What ``Objective.grad`` returns: unpack as ``g, J, J_exact = objective.grad(start, a)``."""

    g: torch.Tensor | None  # [B, H, A] ascent direction (None: non-finite, skipped)
    J: torch.Tensor  # [B] robustness in the guiding semantics
    J_exact: torch.Tensor  # [B] exact robustness of the same prediction (for the records)


class Sampler:
    """One interface for the three methods: ``sample(obs, start, generator, history) -> (chunk
    [H, A], record)``; ``history`` ({signal: [T]}, the executed trace) only with
    ``anchor="episode"``."""

    def __init__(self, policy: DiffusionPolicy, method: str, objective: Objective | None = None, cfg: GuidanceConfig | None = None):
        if method not in ("base", "rank", "guided"):
            raise ValueError(f"method must be 'base', 'rank' or 'guided', got {method!r}")
        if method != "base" and objective is None:
            raise ValueError(f"method {method!r} needs dynamics and a formula")
        self.policy, self.method, self.objective = policy, method, objective
        self.cfg = cfg or GuidanceConfig()

    @torch.no_grad()
    def sample(self, obs: torch.Tensor, start=None, generator: torch.Generator | None = None, history: dict | None = None):
        t0 = time.perf_counter()
        rec = ChunkRecord()
        if self.method == "base":
            chunk = self.policy.sample(obs, generator=generator)[0]
        elif self.method == "rank":
            chunks = self.policy.sample(obs, generator=generator, num_samples=self.cfg.rank_samples)
            tg = time.perf_counter()
            J = self.objective(start, self.policy.action_normalizer.normalize(chunks), semantics="exact", history=history)
            rec.guidance_ms = 1000 * (time.perf_counter() - tg)
            best = int(torch.argmax(torch.nan_to_num(J, nan=-math.inf)))
            rec.rho_first, rec.rho_final = float(J[0]), float(J[best])
            chunk = chunks[best]
        else:
            chunk = self._guided(obs, start, generator, rec, history)
        rec.chunk_ms = 1000 * (time.perf_counter() - t0)
        return chunk, rec

    def _guided(self, obs, start, generator, rec: ChunkRecord, history) -> torch.Tensor:
        cfg, obj = self.cfg, self.objective
        spent, moved = 0.0, False  # moved: some step changed the chunk
        num_steps = self.policy.num_reverse_steps()
        first = 0 if cfg.last_k is None else max(0, num_steps - cfg.last_k)

        def guide(info: StepInfo):
            nonlocal spent, moved
            if info.index < first:
                return None
            t = time.perf_counter()
            x = info.sample if cfg.target == "sample" else info.pred_x0
            g, _, J_exact = obj.grad(start, x[:1], history)
            if rec.guided_steps == 0 and not cfg.decline:
                rho = J_exact if cfg.target == "pred_x0" else obj(start, info.pred_x0[:1], "exact", history)
                rec.rho_first = float(rho[0])
            rec.guided_steps += 1
            spent += time.perf_counter() - t
            if g is None:
                rec.skipped_nonfinite += 1
                return None
            moved = moved or bool(torch.any(g))
            return torch.cat([cfg.scale * g, torch.zeros_like(x[1:])])  # the reference row is not guided

        a = self.policy.sample(obs, generator=generator, guide=guide, branch_at=first if cfg.decline else None)
        t = time.perf_counter()
        a_norm = self.policy.action_normalizer.normalize(a[:1])
        rho = None  # exact robustness of the current a_norm, once known
        for i in range(cfg.final_steps):
            g, _, rho = obj.grad(start, a_norm, history)
            if i == 0:
                rec.rho_denoised = float(rho[0])
            if g is None:
                rec.skipped_nonfinite += 1
                break  # the same chunk would give the same gradient again
            if not torch.any(g):
                break  # above the margin (or a flat objective): further steps change nothing
            a_norm = (a_norm + cfg.final_lr * g).clamp(-1.0, 1.0)
            rho, moved = None, True
        if rho is None:
            rho = obj(start, a_norm, "exact", history)
        if cfg.final_steps == 0:
            rec.rho_denoised = float(rho[0])
        rec.rho_final = float(rho[0])
        chunk = self.policy.action_normalizer.unnormalize(a_norm)[0]
        if cfg.decline:  # the policy's own chunk, unless the guided one predicts better
            own = a[1]
            rho_own = obj(start, self.policy.action_normalizer.normalize(own[None]), "exact", history)
            rec.rho_first = float(rho_own[0])
            if not moved or not bool(rho[0] > rho_own[0]):
                chunk, rec.declined, rec.rho_final = own, moved, rec.rho_first
        spent += time.perf_counter() - t
        rec.guidance_ms = 1000 * spent
        return chunk
