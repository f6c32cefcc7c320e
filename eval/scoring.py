"""A run scored by its own formula, on the states it executed, and the statistics of rates.

The task's span of an episode runs from its first state to the first state at which the task
succeeded, or to its end if it never succeeded; a task whose success comes before its behaviour
is over (Lift: robosuite counts the cube lifted 2 cm up, the lift goes on) extends the span by its
``span_after_success`` steps. The steps after the span are not the task.
Two readings of a formula over that span, both with weak bounds (windows cut at the span's
end):

- **receding**: the way guidance sees the formula. At every chunk start c (every
  ``every`` steps: 0, 8, 16, ...) the formula at time 0 of the next ``horizon`` executed
  states ``s_{c+1} .. s_{c+horizon}``. The episode satisfies it when every chunk start does.
- **episode**: the formula at time 0 of the whole span (``F[0,300] ...`` means "within 300
  steps of the episode's start").

Robustness is reported in the signals' scales (``stl.normalize``), so that it reads the same
for formulas in different units. Rates carry Wilson 95% intervals; a method is compared with
the base policy on the same seeds by an exact McNemar test (both from scipy).
"""

from __future__ import annotations

import math

import numpy as np
import torch

import stl


def task_span(num_states: int, success_at: int | None, after_success: int = 0) -> int:
    """States in the task's span: ``success_at`` is the index of the action after which the
    task first succeeded (state ``success_at + 1``), None if it never did; ``after_success``
    more states belong to it (the task's ``span_after_success``)."""
    return num_states if success_at is None else min(num_states, success_at + 2 + after_success)


def conditions(formula: stl.Formula) -> list[stl.Formula]:
    """The parts of a formula through which it can hold vacuously: every implication (true
    wherever its antecedent is false) and every until (true at once wherever its right side
    already holds), outermost first."""
    out = [formula] if isinstance(formula, (stl.Implies, stl.Until)) else []
    for child in formula.children:
        out += conditions(child)
    return out


def vacuity(formula: stl.Formula, sig: dict) -> dict | None:
    """Whether an episode's span ``sig`` (``{name: [n]}`` tensors) met each of the formula's
    ``conditions`` only vacuously: an implication whose antecedent never held at any step of
    the span, an until whose right side held at its first step. ``{"conditions": [{"formula",
    "kind", "vacuous"}], "vacuous": every one vacuous}``, or None for a formula without any."""
    parts = conditions(formula)
    if not parts:
        return None
    rows = []
    for c in parts:
        if isinstance(c, stl.Implies):
            trace = c.left.robustness_trace({k: v[None] for k, v in sig.items() if k in c.left.signals}, bounds="weak")
            rows.append({"formula": str(c), "kind": "implication", "vacuous": bool((trace < 0).all())})
        else:
            first = c.psi.robustness({k: v[None] for k, v in sig.items() if k in c.psi.signals}, bounds="weak")
            rows.append({"formula": str(c), "kind": "until", "vacuous": bool(first[0] >= 0)})
    return {"conditions": rows, "vacuous": all(r["vacuous"] for r in rows)}


def score_episode(formula: stl.Formula, signals: dict, success_at: int | None, every: int, horizon: int,
                  scales: dict | None = None, per_chunk: bool = False, after_success: int = 0) -> dict:
    """One episode's formula scores from its signals ``{name: [T]}`` over every state.

    Returns ``{"span": n, "receding": {"satisfied", "chunks", "chunks_satisfied", "robustness"
    (the lowest chunk start's), "first_violation" (where any chunk start is violated: its "step"
    and the "clause" of ``stl.clauses`` lowest there)}, "episode": {"satisfied", "robustness", "violation"
    (where violated: the "clause" lowest over the whole span)}}``, and ``"vacuity"``
    (``vacuity``) for a formula with an implication or an until; ``per_chunk``: also
    ``receding["per_chunk"]``, every chunk start's robustness in order; ``after_success``: the
    task's ``span_after_success``."""
    phi = stl.normalize(formula, scales or {})
    n = task_span(len(next(iter(signals.values()))), success_at, after_success)
    sig = {k: torch.as_tensor(np.asarray(signals[k][:n], dtype=np.float64)) for k in phi.signals}
    starts = [c for c in range(0, n, every) if c + 1 < n]
    if starts:  # one batch of windows [chunks, horizon], the last ones cut at the span's end
        idx = torch.as_tensor([[min(c + 1 + j, n - 1) for j in range(horizon)] for c in starts])
        cut = [min(horizon, n - 1 - c) for c in starts]
        rho = []
        for length in sorted(set(cut)):
            rows = [i for i, m in enumerate(cut) if m == length]
            windows = {k: v[idx[rows, :length]] for k, v in sig.items()}
            rho += list(zip(rows, phi.robustness(windows, bounds="weak").tolist()))
        chunk_rho = np.array([r for _, r in sorted(rho)])
    else:
        chunk_rho = np.zeros(0)
    whole = float(phi.robustness({k: v[None] for k, v in sig.items()}, bounds="weak")[0])
    vac = vacuity(phi, sig)
    first = None
    if np.any(chunk_rho < 0):  # the evidence: which clause the first violated chunk breaks, from which step
        i = int(np.argmax(chunk_rho < 0))
        c, length = starts[i], cut[i]
        window = {k: v[idx[i : i + 1, :length]] for k, v in sig.items()}
        first = {"step": c, "clause": _lowest_clause(formula, window, scales)}
    broken = None
    if whole < 0:  # the episode reading's evidence: the clause lowest over the whole span
        broken = {"clause": _lowest_clause(formula, {k: v[None] for k, v in sig.items()}, scales)}
    return {
        "span": n,
        "receding": {"satisfied": bool(np.all(chunk_rho >= 0)), "chunks": len(chunk_rho),
                     "chunks_satisfied": int(np.sum(chunk_rho >= 0)),
                     "robustness": float(chunk_rho.min()) if len(chunk_rho) else math.inf,
                     **({"first_violation": first} if first else {}),
                     **({"per_chunk": chunk_rho.tolist()} if per_chunk else {})},
        "episode": {"satisfied": whole >= 0, "robustness": whole, **({"violation": broken} if broken else {})},
        **({"vacuity": vac} if vac is not None else {}),
    }


def _lowest_clause(formula: stl.Formula, window: dict, scales: dict | None) -> str:
    """The clause of ``stl.clauses(formula)`` of lowest robustness over ``window`` ({name: [1, T]})."""
    parts = stl.clauses(formula)
    rho = [float(stl.normalize(p, scales or {}).robustness(window, bounds="weak")[0]) for p in parts]
    return str(parts[int(np.argmin(rho))])


def wilson(k: int, n: int) -> list[float]:
    """The Wilson 95% interval [lo, hi] of k successes in n trials ([nan, nan] when n = 0)."""
    if n == 0:
        return [math.nan, math.nan]
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=0.95, method="wilson")
    return [float(ci.low), float(ci.high)]


def rate(flags) -> dict:
    """{"rate", "ci" (Wilson 95%), "count" (of true), "n"} of a list of booleans."""
    flags = [bool(f) for f in flags]
    k, n = sum(flags), len(flags)
    return {"rate": k / n if n else math.nan, "ci": wilson(k, n), "count": k, "n": n}


def mcnemar(base: dict, other: dict) -> dict:
    """Paired comparison on the seeds both hold: ``base``/``other`` map seed -> bool (the
    outcome counted as good). Returns the seeds the method fixed (false in base, true in the
    method), broke (the reverse), and the exact McNemar p-value (a two-sided binomial test of
    the discordant pairs, p = 1 when there are none)."""
    seeds = sorted(set(base) & set(other))
    fixed = [s for s in seeds if not base[s] and other[s]]
    broke = [s for s in seeds if base[s] and not other[s]]
    d = len(fixed) + len(broke)
    if d == 0:
        p = 1.0
    else:
        from scipy.stats import binomtest

        p = float(binomtest(len(fixed), d, 0.5).pvalue)
    return {"paired": len(seeds), "fixed": len(fixed), "broke": len(broke), "p": p,
            "fixed_seeds": fixed, "broke_seeds": broke}
