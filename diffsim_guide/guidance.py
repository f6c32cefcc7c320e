"""STL-guided sampling and the baselines, over any dynamics backend.

At reverse step k the sampler adds the gradient of the objective to the step's mean::

    a^{k-1} = mean_theta(a^k, s_t, k) + scale * grad_{a^k} J(phi, a^k, s_t) + std_k * eps
    J(phi, a, s_t) = rho_phi( f(s_t, a)_{1..h} )

then takes a few plain gradient-ascent steps on J from the final chunk a^0. The gradient is
taken in the policy's normalized action space; robustness is counted in the signals' typical
scales and every step has one norm (``GuidanceConfig``: the same wish in any unit is guided
alike). The guided chunk is executed only where its predicted robustness beats the chunk the
policy samples from the same noise (``decline``: guidance does no harm where it cannot help),
and, with ``progress_tol``, only where it predicts no less of the task's progress (the task's
``progress``: how far the episode has come, in metres) at the prediction's end than that
chunk, less the tolerance and less the share ``1 - progress_keep`` of the progress that chunk
makes: a wish may slow the task (a speed limit), but one that would stall it (a wall in the
way, a hand that hovers over the grasp) is declined, not obeyed.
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
from typing import Any, NamedTuple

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
    # the task's progress at the prediction's end of the policy's own chunk and of the guided one
    # (with progress_tol), and whether the guided chunk was declined for progress alone
    progress_own: float = math.nan
    progress_guided: float = math.nan
    declined_progress: bool = False
    # the chunk that ran fell short of the progress rule, but at its predicted pace the task ends
    # within the budget of the steps left (``progress_budget``)
    budgeted: bool = False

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
    open_ended = _unbounded_obligation(formula)
    if open_ended is not None and not truncate:  # as F[0,100] is refused: an obligation past the prediction
        raise stl.HorizonError(
            f"{open_ended} has no deadline, so the chunk reading would ask it of every {horizon}-step prediction; "
            f"bound it (F[0,{horizon - 1}]), read it over the episode (--anchor episode) or pass --truncate")


def _unbounded_obligation(formula: stl.Formula) -> stl.Formula | None:
    """The first eventually or until without an upper bound in ``formula`` (an always without one
    reads naturally over each prediction: it asks nothing the window cannot show)."""
    if isinstance(formula, (stl.Eventually, stl.Until)) and formula.b == math.inf:
        return formula
    for child in formula.children:
        found = _unbounded_obligation(child)
        if found is not None:
            return found
    return None


def keeps_task(cfg: GuidanceConfig, p: torch.Tensor, p_ref: torch.Tensor,
               steps_left: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Whether candidate predictions keep the task against a reference (the policy's own chunk):
    ``p`` [n, H] and ``p_ref`` [n or 1, H] the task's progress over each prediction (0 at success).

    The rule: the candidate ends at most ``progress_tol`` and the share ``1 - progress_keep`` of the
    reference's own gain below the reference, and is no stall (``progress_stall``: it gains at most
    that much over its prediction where the reference gains more and success is not reached; the
    tolerance alone would let a hand that waits at the last few centimetres wait for ever). The
    budget (``progress_budget``, with ``steps_left`` [n]): a candidate that falls short, but no
    stall, still keeps the task where, at the pace it predicts, the way left at its end takes at
    most that share of the episode's steps left after the prediction (a slow wish obeyed while
    there is time). Returns (keeps [n], kept by the budget alone [n])."""
    assert cfg.progress_tol is not None, "keeps_task needs the progress rule (progress_tol)"
    made = (p_ref[:, -1] - p_ref[:, 0]).clamp(min=0.0)
    gain = p[:, -1] - p[:, 0]
    rule = p[:, -1] >= p_ref[:, -1] - cfg.progress_tol - (1.0 - cfg.progress_keep) * made
    floor = 0.0 if cfg.progress_stall is None else cfg.progress_stall
    if cfg.progress_stall is not None:
        rule = rule & ~((gain <= floor) & (made > floor) & (p[:, -1] < 0.0))
    if cfg.progress_budget is None or steps_left is None:
        return rule, torch.zeros_like(rule)
    H = p.shape[1]
    pace = gain / max(H - 1, 1)  # metres a step over the prediction
    left = (-p[:, -1]).clamp(min=0.0)
    room = cfg.progress_budget * (steps_left.to(p.dtype) - H).clamp(min=0.0)
    fits = (left <= 0.0) | ((gain > floor) & (left <= room * pace))
    return rule | fits, fits & ~rule


class Objective:
    """J(a) = robustness of the formula over the dynamics' prediction from ``start`` (after
    ``history``, the executed signals, with ``anchor="episode"``).

    ``scales``: the signals' typical scales (the task's signal table); with
    ``cfg.normalize`` robustness is counted in them (``stl.normalize``); None: every scale is 1,
    robustness in the formula's own units. ``progress``: the task's progress measure
    ({name: [B, T]} -> [B, T], ``Task.progress``), read by ``measure``; None: not measured."""

    def __init__(self, policy: DiffusionPolicy, dynamics: Dynamics, formula: stl.Formula, cfg: GuidanceConfig,
                 scales: dict | None = None, progress=None):
        self.policy, self.dynamics, self.cfg, self.progress = policy, dynamics, cfg, progress
        self.formula = stl.normalize(formula, scales) if cfg.normalize and scales else formula
        if cfg.antecedents == "held":  # the same robustness; no gradient through an antecedent
            self.formula = stl.held_antecedents(self.formula)
        self.horizon = min(cfg.horizon or dynamics.horizon, policy.config.horizon)
        check_formula(formula, dynamics, self.horizon, cfg.truncate or cfg.anchor == "episode")

    def signals(self, start, a_norm: torch.Tensor, history: dict | list | None = None) -> dict | list:
        """a_norm: [B, H, A] normalized actions -> the formula's signals over the prediction,
        after ``history`` ({name: [T]}, the executed trace) when given.

        A batch that mixes episodes (lockstep) gives ``start`` and ``history`` as lists of one
        per row; the histories differ in length, so the result is then a list of
        ``(rows, signals)``, one per run of consecutive rows that share a history."""
        return self._with_history(self._rollout(start, a_norm), history)

    def _rollout(self, start, a_norm: torch.Tensor) -> dict:
        actions = self.policy.action_normalizer.unnormalize(a_norm)[:, : self.horizon]
        return self.dynamics.rollout(start, actions)

    def _with_history(self, sig: dict, history) -> dict | list:
        if history is None:
            return {k: sig[k] for k in self.formula.signals}
        if isinstance(history, list):
            return [(rows, self._after(history[rows.start], {k: v[rows] for k, v in sig.items()}))
                    for rows in _runs(history)]
        return self._after(history, sig)

    def _after(self, history: dict, sig: dict) -> dict:
        B = next(iter(sig.values())).shape[0]
        return {k: torch.cat([torch.as_tensor(history[k], dtype=sig[k].dtype).expand(B, -1), sig[k]], -1)
                for k in self.formula.signals}

    def robustness(self, signals: dict | list, semantics: str | None = None) -> torch.Tensor:
        """J of signals ``{name: [B, T]}`` (or of what ``signals`` returns for a mixed batch).
        With ``anchor="episode"`` and the optimistic future, the trace is padded (with its last
        value) to cover the formula's windows, and the padding is the unknown future
        (``Formula.robustness(known=T)``)."""
        if isinstance(signals, list):
            return torch.cat([self.robustness(sig, semantics) for _, sig in signals])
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

    def measure(self, start, a_norm: torch.Tensor, history: dict | list | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(exact J [B], the task's progress over the prediction [B, H]; NaN without
        ``progress``) of one prediction."""
        sig = self._rollout(start, a_norm)
        J = self.robustness(self._with_history(sig, history), "exact")
        if self.progress is None:
            return J, torch.full((len(J), self.horizon), math.nan, dtype=J.dtype)
        return J, self.progress(sig).to(J.dtype)

    def grad(self, start, a_norm: torch.Tensor, history: dict | list | None = None) -> "Gradient":
        """dJ/da (clipped; rows with a non-finite gradient are zero and flagged in ``finite``,
        and ``g`` is None when no row is finite), J, and the exact robustness of the same
        prediction. With a margin, chunks already above it get a zero gradient. A backend that
        estimates its Jacobian in the forward pass (``gradient_in_forward``: the simulators)
        first checks the margin with one plain rollout and estimates only the rows below it;
        the others check it on the differentiable forward pass itself. Row i's result is the
        same whichever rows share its batch."""
        margin = self.cfg.margin
        if margin is not None and self.dynamics.gradient_in_forward:
            with torch.no_grad():
                sig = self.signals(start, a_norm, history)
                J = self.robustness(sig)
            below = (J < margin).nonzero().flatten().tolist()
            if len(below) < len(J):
                J_exact = self.robustness(sig, "exact")
                g = torch.zeros_like(a_norm)
                finite = torch.ones(len(J), dtype=torch.bool)
                if below:
                    part = self._grad(_rows(start, below), a_norm[below], _rows(history, below))
                    if part.g is not None:
                        g[below] = part.g
                    finite[below] = part.finite
                return Gradient(g if bool(finite.any()) else None, J, J_exact, finite)
        return self._grad(start, a_norm, history)

    def _grad(self, start, a_norm: torch.Tensor, history) -> "Gradient":
        margin = self.cfg.margin
        a = a_norm.detach().clone().requires_grad_(True)
        with torch.enable_grad():
            sig = self.signals(start, a, history)
            J = self.robustness(sig)
            with torch.no_grad():
                J_exact = self.robustness(sig, "exact")
            if margin is not None and bool(torch.all(J >= margin)):
                return Gradient(torch.zeros_like(a_norm), J.detach(), J_exact, torch.ones(len(J), dtype=torch.bool))
            (g,) = torch.autograd.grad(J.sum(), a)
        J = J.detach()
        finite = torch.isfinite(g).flatten(1).all(1)
        if not bool(finite.any()):
            return Gradient(None, J, J_exact, finite)
        g = torch.where(finite[:, None, None], g, 0.0)
        if self.cfg.frozen_dims:
            g[..., list(self.cfg.frozen_dims)] = 0.0
        if margin is not None:
            g = g * (J < margin)[:, None, None]
        if self.cfg.clip is not None:
            norm = g.flatten(1).norm(dim=1)[:, None, None]
            ratio = self.cfg.clip / norm.clamp(min=1e-30)
            g = g * (torch.where(norm > 1e-12, ratio, 0.0) if self.cfg.unit_step else torch.clamp(ratio, max=1.0))
        return Gradient(g, J, J_exact, finite)


class Gradient(NamedTuple):
    """What ``Objective.grad`` returns: unpack as ``g, J, J_exact, finite = objective.grad(start, a)``."""

    g: torch.Tensor | None  # [B, H, A] ascent direction (None: no row finite, skipped)
    J: torch.Tensor  # [B] robustness in the guiding semantics
    J_exact: torch.Tensor  # [B] exact robustness of the same prediction (for the records)
    finite: torch.Tensor  # [B] bool: the row's gradient was finite (a non-finite row's g is zero)


def _runs(history: list) -> list[slice]:
    """The runs of consecutive rows that share one history object (one episode's rows)."""
    cuts = [i for i in range(1, len(history)) if history[i] is not history[i - 1]]
    return [slice(a, b) for a, b in zip([0, *cuts], [*cuts, len(history)])]


def _rows(per_row, idx: list):
    """The rows ``idx`` of a per-row list (a mixed batch's starts or histories); anything else is
    shared by every row and returned as it is."""
    return [per_row[i] for i in idx] if isinstance(per_row, list) else per_row


class Request(NamedTuple):
    """What one episode gives the sampler for one chunk."""

    obs: torch.Tensor  # [To, Do] raw observations
    generator: torch.Generator | None  # the episode's own: its noise does not depend on the batch
    start: Any = None  # the dynamics' start(env) (None for base)
    history: dict | None = None  # {signal: [T]} the executed trace, with anchor="episode"
    refine_start: Any = None  # the refining dynamics' start(env), for a Sampler with ``refine``
    steps_left: int | None = None  # the episode's steps from this chunk on (the progress budget's)


class Sampler:
    """One interface for the three methods: ``sample(obs, start, generator, history) -> (chunk
    [H, A], record)``; ``history`` ({signal: [T]}, the executed trace) only with
    ``anchor="episode"``. ``sample_many(requests)`` samples the chunks of many episodes in one
    batch (lockstep evaluation): one denoiser call per reverse step and one dynamics call per
    gradient for all of them; each episode's chunk is the one ``sample`` gives it alone, up to
    the batched arithmetic's rounding. A record's times are the batch's, shared out evenly.

    ``refine``: a second objective (the same formula over other dynamics, a simulator) for the
    final ascent steps and the do-no-harm comparison, while ``objective`` guides the reverse
    steps: the simulator's true gradient for the last word, at the cost of ``final_steps``
    gradients a chunk. The records' robustness is then the refining dynamics'."""

    def __init__(self, policy: DiffusionPolicy, method: str, objective: Objective | None = None, cfg: GuidanceConfig | None = None,
                 refine: Objective | None = None):
        if method not in ("base", "rank", "guided"):
            raise ValueError(f"method must be 'base', 'rank' or 'guided', got {method!r}")
        if method != "base" and objective is None:
            raise ValueError(f"method {method!r} needs dynamics and a formula")
        if refine is not None and method != "guided":
            raise ValueError("only guidance takes a refining objective")
        self.policy, self.method, self.objective, self.refine = policy, method, objective, refine
        self.cfg = cfg or GuidanceConfig()

    def sample(self, obs: torch.Tensor, start=None, generator: torch.Generator | None = None, history: dict | None = None):
        return self.sample_many([Request(obs, generator, start, history)])[0]

    @torch.no_grad()
    def sample_many(self, requests: list[Request]) -> list[tuple[torch.Tensor, ChunkRecord]]:
        """One (chunk [H, A], record) per request, in order."""
        t0 = time.perf_counter()
        E = len(requests)
        recs = [ChunkRecord() for _ in requests]
        obs = torch.stack([r.obs for r in requests])
        gens = requests[0].generator if E == 1 else [r.generator for r in requests]
        if self.method == "base":
            chunks = list(self.policy.sample(obs, generator=gens))
        elif self.method == "rank":
            chunks = self._rank(obs, gens, requests, recs)
        else:
            chunks = self._guided(obs, gens, requests, recs)
        for rec in recs:
            rec.chunk_ms = 1000 * (time.perf_counter() - t0) / E
        return list(zip(chunks, recs))

    @staticmethod
    def _per_row(requests: list[Request], field: str, n: int = 1):
        """The requests' starts (or histories) for a batch of ``n`` rows per request: the one
        request's own when there is one (every backend takes that), else a list of one per row."""
        if len(requests) == 1:
            return getattr(requests[0], field)  # a Request field by name
        if all(getattr(r, field) is None for r in requests):
            return None
        return [getattr(r, field) for r in requests for _ in range(n)]

    @staticmethod
    def _steps_left(requests: list[Request], n: int = 1) -> torch.Tensor | None:
        """[len(requests) * n] each row's episode's steps left (None where a request has none)."""
        if any(r.steps_left is None for r in requests):
            return None
        return torch.tensor([r.steps_left for r in requests for _ in range(n)])

    def _protects_task(self, obj: "Objective") -> bool:
        return self.cfg.progress_tol is not None and obj.progress is not None

    def _objective(self) -> "Objective":
        assert self.objective is not None, "rank and guided sample with an objective (__init__ checks it)"
        return self.objective

    def _rank(self, obs, gens, requests, recs) -> list[torch.Tensor]:
        """The draw of highest robustness; with ``rank_keeps_task``, among the draws that keep the
        task against the first (``keeps_task``; the first always qualifies and wins ties)."""
        cfg, N, E, objective = self.cfg, self.cfg.rank_samples, len(requests), self._objective()
        chunks = self.policy.sample(obs, generator=gens, num_samples=N)  # [E * N, H, A], episode by episode
        tg = time.perf_counter()
        start, history = self._per_row(requests, "start", N), self._per_row(requests, "history", N)
        a_norm = self.policy.action_normalizer.normalize(chunks)
        protect = cfg.rank_keeps_task and self._protects_task(objective)
        if protect:
            J, progress = objective.measure(start, a_norm, history)
            p = progress.view(E, N, -1)
            left = self._steps_left(requests, N)
            keeps, budgeted = keeps_task(cfg, progress, p[:, 0].repeat_interleave(N, 0), left)
            keeps, budgeted = keeps.view(E, N), budgeted.view(E, N)
            keeps[:, 0] = True
        else:
            J = objective(start, a_norm, semantics="exact", history=history)
        J = J.view(E, N)
        scores = torch.nan_to_num(J, nan=-math.inf)
        if protect:
            scores = torch.where(keeps, scores, -math.inf)
        best = torch.argmax(scores, dim=1)
        spent_ms = 1000 * (time.perf_counter() - tg) / E
        for e, rec in enumerate(recs):
            rec.guidance_ms = spent_ms
            rec.rho_first, rec.rho_final = float(J[e, 0]), float(J[e, best[e]])
            if protect:
                b = int(best[e])
                rec.progress_own, rec.progress_guided = float(p[e, 0, -1]), float(p[e, b, -1])
                rec.declined_progress = bool((J[e] > J[e, b]).any())  # a better draw was refused for the task
                rec.budgeted = bool(budgeted[e, b])
        return [chunks[e * N + int(best[e])] for e in range(E)]

    def _guided(self, obs, gens, requests, recs) -> list[torch.Tensor]:
        cfg, obj = self.cfg, self._objective()
        K = cfg.judge_samples if self.refine is not None else 1  # guided chunks an episode, judged by refine
        E = len(requests) * K  # rows: each episode's K consecutive
        start, history = self._per_row(requests, "start", K), self._per_row(requests, "history", K)
        spent = 0.0
        moved = torch.zeros(E, dtype=torch.bool)  # moved: some step changed the row's chunk
        num_steps = self.policy.num_reverse_steps()
        first = 0 if cfg.last_k is None else max(0, num_steps - cfg.last_k)

        def guide(info: StepInfo):
            nonlocal spent, moved
            if info.index < first:
                return None
            t = time.perf_counter()
            x = info.sample if cfg.target == "sample" else info.pred_x0
            g, _, J_exact, finite = obj.grad(start, x[:E], history)
            if recs[0].guided_steps == 0 and not cfg.decline:
                rho = J_exact if cfg.target == "pred_x0" else obj(start, info.pred_x0[:E], "exact", history)
                for e, rec in enumerate(recs):
                    rec.rho_first = float(rho[e])
            for e, rec in enumerate(recs):
                rec.guided_steps += 1
                rec.skipped_nonfinite += int(not finite[e])
            spent += time.perf_counter() - t
            if g is None:
                return None
            moved = moved | g.flatten(1).any(1)
            return torch.cat([cfg.scale * g, torch.zeros_like(x[E:])])  # the reference rows are not guided

        a = self.policy.sample(obs, generator=gens, guide=guide, num_samples=K, branch_at=first if cfg.decline else None)
        t = time.perf_counter()
        if self.refine is not None:  # the last word is the refining dynamics'
            obj, start = self.refine, self._per_row(requests, "refine_start", K)
        a_norm = self.policy.action_normalizer.normalize(a[:E])
        rho = torch.full((E,), math.nan)  # exact robustness of each row's current a_norm, once known
        known = torch.zeros(E, dtype=torch.bool)
        if cfg.final_keep_best:  # the ascent's best iterate per row
            best, best_rho = a_norm.clone(), torch.full((E,), -math.inf)
        live = list(range(E))  # rows still taking ascent steps
        for i in range(cfg.final_steps):
            if not live:
                break
            g, _, r, finite = obj.grad(_rows(start, live), a_norm[live], _rows(history, live))
            rho[live], known[live] = r, True
            if cfg.final_keep_best:
                for n, e in enumerate(live):
                    if bool(r[n] > best_rho[e]):
                        best[e], best_rho[e] = a_norm[e], r[n]
            if i == 0:
                for e in live:
                    recs[e // K].rho_denoised = float(rho[e])  # (K > 1: the episode's last row's)
            still = []
            for n, e in enumerate(live):
                if g is None or not finite[n]:
                    recs[e // K].skipped_nonfinite += 1  # the same chunk would give the same gradient again
                elif bool(g[n].any()):  # else above the margin (or a flat objective): nothing changes
                    a_norm[e] = (a_norm[e] + cfg.final_lr * g[n]).clamp(-1.0, 1.0)
                    known[e], moved[e] = False, True
                    still.append(e)
            live = still
        if K > 1:  # the judge measures every row itself
            chunks = self._judge(obj, start, history, a, a_norm, moved, recs, K, self._steps_left(requests))
            spent += time.perf_counter() - t
            for rec in recs:
                rec.guidance_ms = 1000 * spent / len(recs)
            return chunks
        unknown = (~known).nonzero().flatten().tolist()
        if unknown:
            rho[unknown] = obj(_rows(start, unknown), a_norm[unknown], "exact", _rows(history, unknown))
        if cfg.final_keep_best:  # the last step's chunk only where it predicts at least the best before it
            back = best_rho > torch.nan_to_num(rho, nan=-math.inf)
            a_norm[back], rho[back] = best[back], best_rho[back]
        chunks = list(self.policy.action_normalizer.unnormalize(a_norm))
        for e, rec in enumerate(recs):
            if cfg.final_steps == 0:
                rec.rho_denoised = float(rho[e])
            rec.rho_final = float(rho[e])
        if cfg.decline:  # the policy's own chunk, unless the guided one predicts better
            own = a[E:]
            rho_own, p_own = obj.measure(start, self.policy.action_normalizer.normalize(own), history)
            stalls, budgeted = torch.zeros(E, dtype=torch.bool), torch.zeros(E, dtype=torch.bool)
            if self._protects_task(obj) and bool(moved.any()):
                _, p_guided = obj.measure(start, a_norm, history)
                keeps, budgeted = keeps_task(cfg, p_guided, p_own, self._steps_left(requests))
                stalls = ~keeps
                for e, rec in enumerate(recs):
                    rec.progress_own, rec.progress_guided = float(p_own[e, -1]), float(p_guided[e, -1])
            for e, rec in enumerate(recs):
                rec.rho_first = float(rho_own[e])
                better = bool(rho[e] > rho_own[e])
                if not moved[e] or not better or stalls[e]:
                    chunks[e], rec.declined, rec.rho_final = own[e], bool(moved[e]), rec.rho_first
                    rec.declined_progress = bool(moved[e] and better and stalls[e])
                else:
                    rec.budgeted = bool(budgeted[e])
        spent += time.perf_counter() - t
        for rec in recs:
            rec.guidance_ms = 1000 * spent / E
        return chunks

    def _judge(self, obj: "Objective", start, history, a, a_norm, moved, recs, K: int,
               steps_left: torch.Tensor | None) -> list[torch.Tensor]:
        """Each episode's chunk among its K guided rows and their K unguided copies (``a[E:]``, the
        policy's own from the same noise): the one of highest exact robustness under ``obj`` (the
        refining dynamics) whose predicted progress keeps the rule against the first copy, the
        episode's reference (which always qualifies, and wins ties)."""
        cfg, E = self.cfg, len(a_norm)
        norm = self.policy.action_normalizer
        own = norm.normalize(a[E:]) if cfg.decline else a_norm
        rows = torch.cat([own, a_norm])  # per episode: its K copies, then (further down) its K guided rows
        starts = start + start if isinstance(start, list) else start
        hist = history + history if isinstance(history, list) else history
        J, progress = obj.measure(starts, rows, hist)
        J = torch.nan_to_num(J, nan=-math.inf)
        raw = torch.cat([a[E:] if cfg.decline else a[:E], norm.unnormalize(a_norm)])
        chunks = []
        for n, rec in enumerate(recs):
            mine = list(range(n * K, (n + 1) * K))
            cand = mine + [E + i for i in mine]  # the reference (the first copy) first: it wins ties
            ref = mine[0]
            ok, budgeted = torch.ones(len(cand), dtype=torch.bool), torch.zeros(len(cand), dtype=torch.bool)
            if self._protects_task(obj):
                left = None if steps_left is None else steps_left[n].expand(len(cand))
                ok, budgeted = keeps_task(cfg, progress[cand], progress[ref:ref + 1], left)
                ok[0] = True
                rec.progress_own = float(progress[ref, -1])
            scores = torch.where(ok, J[cand], -math.inf)
            best = int(torch.argmax(scores))
            pick = cand[best]
            guided_rows = [E + i for i in mine]
            top_guided = guided_rows[int(torch.argmax(J[guided_rows]))]
            rec.progress_guided = float(progress[top_guided, -1])  # NaN without the task's progress
            rec.rho_first, rec.rho_final = float(J[ref]), float(J[pick])
            any_moved = bool(moved[mine].any())
            rec.declined = any_moved and pick < E  # an unguided copy runs
            rec.declined_progress = rec.declined and bool((J[guided_rows] > J[pick]).any())
            rec.budgeted = bool(budgeted[best])
            chunks.append(raw[pick])
        return chunks

