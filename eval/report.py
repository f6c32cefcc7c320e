"""Metrics over episodes, the table (Markdown, CSV, JSON) and plots, for any task.

The generic columns (episodes, success, chunk time, guidance's share) come from the episodes
themselves; the task adds its own (``Task.summarize``, ``Task.table_columns``) and its plots.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from diffsim_guide import jsonio
from diffsim_guide.types import Task
from eval.scoring import mcnemar, rate, wilson


def vacuous(score: dict, reading: str = "receding") -> bool | None:
    """Whether one episode's score (``eval.scoring.score_episode``) satisfied its formula only
    vacuously (``eval.scoring.vacuity``): None for a formula without an implication or until,
    or a score recorded before vacuity was."""
    v = score.get("vacuity")
    return None if v is None else bool(score[reading]["satisfied"] and v["vacuous"])

LABELS = {"base": "Base policy", "rank": "Sample & rank", "guided": "Guidance"}


def formula_summary(episodes: list[dict], text: str) -> dict:
    """The ``formula`` object of one method: both readings (``eval.scoring``) of formula
    ``text`` over its episodes, with Wilson intervals; robustness in signal scales."""
    sc = [e["scores"][text] for e in episodes]
    rec, epi = rate(s["receding"]["satisfied"] for s in sc), rate(s["episode"]["satisfied"] for s in sc)
    share = [s["receding"]["chunks_satisfied"] / s["receding"]["chunks"] for s in sc if s["receding"]["chunks"]]
    vac = [vacuous(s) for s in sc]
    extra = {}
    if sc and all(v is not None for v in vac):  # satisfied only vacuously, in the receding reading
        r = rate(vac)
        extra["vacuous"] = {"satisfied": r["rate"], "satisfied_ci": r["ci"], "count": r["count"]}
    return {
        **extra,
        "text": text,
        "receding": {"satisfied": rec["rate"], "satisfied_ci": rec["ci"], "count": rec["count"],
                     "chunks_satisfied": float(np.mean(share)) if share else float("nan"),
                     "robustness_median": _median(s["receding"]["robustness"] for s in sc)},
        "episode": {"satisfied": epi["rate"], "satisfied_ci": epi["ci"], "count": epi["count"],
                    "robustness_median": _median(s["episode"]["robustness"] for s in sc)},
    }


def _median(values) -> float:
    """The median of numbers read back from JSON (where null stands for a non-finite value)."""
    v = np.array([np.nan if x is None else x for x in values], dtype=float)
    return float(np.median(v))


def summarize(episodes: list[dict], task: Task, spec: str | None = None) -> dict:
    """Per method: episodes, success (with its Wilson interval), the run's formula ``spec``
    in both readings (``formula``), the paired comparison with base on the same seeds
    (``vs_base``: success and the formula's receding reading), chunk_ms, guidance_ms,
    guidance_share, declined and guided chunks, skipped_nonfinite, seeds, and the task's
    metrics (``Task.summarize``, whose ``*_count`` entries get intervals here too)."""
    out = {}
    by_method = {m: [e for e in episodes if e["method"] == m] for m in sorted({e["method"] for e in episodes}, key=_order)}
    for m, es in by_method.items():
        succ = rate(e["success"] for e in es)
        s = {
            "episodes": len(es),
            "success": succ["rate"], "success_ci": succ["ci"],
            **task.summarize(es),
            "chunk_ms": float(np.mean([e["chunk_ms"] for e in es])),
            "guidance_ms": float(np.mean([e["guidance_ms"] for e in es])),
            "guidance_share": float(np.sum([e["guidance_ms"] for e in es]) / max(1e-9, np.sum([e["chunk_ms"] for e in es]))),
            **chunk_counts(es),
            "skipped_nonfinite": int(np.sum([e["skipped_nonfinite"] for e in es])),
            "seeds": sorted(e["seed"] for e in es),
        }
        for key in [k for k in s if k.endswith("_count")]:  # the task's rates: give them intervals
            s[key[: -len("_count")] + "_ci"] = wilson(s[key], len(es))
        if spec is not None and all(spec in e.get("scores", {}) for e in es):
            s["formula"] = formula_summary(es, spec)
        out[m] = s
    if "base" in by_method:
        base = by_method["base"]
        for m, es in by_method.items():
            if m == "base":
                continue
            ok = lambda e: e["scores"][spec]["receding"]["satisfied"]  # noqa: E731
            scored = "formula" in out[m] and "formula" in out["base"]
            out[m]["vs_base"] = vs_base(base, es, ok if scored else None,
                                        (lambda e: vacuous(e["scores"][spec])) if scored else None)
    return out


def chunk_counts(episodes: list[dict]) -> dict:
    """The guided chunks of some episodes, those of them declined for the policy's own, and
    those declined for the task's progress alone (``progress_tol``)."""
    chunks = [c for e in episodes for c in e["chunks"]]
    stopped = sorted(e["conflict_step"] for e in episodes if e.get("conflict_step") is not None)
    return {"guided_chunks": int(sum(bool(c.get("guided_steps")) for c in chunks)),
            "declined_chunks": int(sum(bool(c.get("declined")) for c in chunks)),
            "declined_progress": int(sum(bool(c.get("declined_progress")) for c in chunks)),
            "budgeted_chunks": int(sum(bool(c.get("budgeted")) for c in chunks)),
            "conflict_episodes": len(stopped), "conflict_median_step": stopped[len(stopped) // 2] if stopped else None}


def declined_text(c: dict) -> str:
    """'D of G' guided chunks declined, how many of them for progress, how many ran under the
    progress budget, and the episodes whose guidance a conflict stopped (``conflict_after``),
    where any were."""
    p, b, n = c.get("declined_progress", 0), c.get("budgeted_chunks", 0), c.get("conflict_episodes", 0)
    notes = [f"{p} for progress"] * bool(p) + [f"{b} on the budget"] * bool(b)
    text = f"{c['declined_chunks']} of {c['guided_chunks']}" + (f" ({', '.join(notes)})" if notes else "")
    return text + (f"; a conflict stopped guidance in {n} episodes (median step {c['conflict_median_step']})" if n else "")


def vs_base(base: list[dict], episodes: list[dict], satisfied=None, vacuous_in=None) -> dict:
    """The paired comparison of a method's episodes with base's on the seeds both hold
    (``eval.scoring.mcnemar``): of success, of ``satisfied(episode)`` when given, and, when
    ``vacuous_in(episode)`` (``vacuous`` of its score) is known for every episode of both, of
    not being satisfied only vacuously (``vacuity``: 'broke' counts the seeds that became so)."""
    pair = lambda ok: mcnemar({e["seed"]: ok(e) for e in base}, {e["seed"]: ok(e) for e in episodes})  # noqa: E731
    out = {"success": pair(lambda e: e["success"]), **({"formula": pair(satisfied)} if satisfied else {})}
    if vacuous_in is not None and all(vacuous_in(e) is not None for e in base + episodes):
        out["vacuity"] = pair(lambda e: not vacuous_in(e))
    return out


def _order(m: str):
    kind = m.split("-")[0]
    return ({"base": 0, "rank": 1, "guided": 2}.get(kind, 3), m)


def label(method: str) -> str:
    kind, _, dyn = method.partition("-")
    return LABELS.get(kind, method) + (f" ({dyn})" if dyn else "")


def _get(s: dict, key: str):
    """``s["a"]["b"]`` for the key "a.b"; None where a part is missing."""
    for part in key.split("."):
        if not isinstance(s, dict) or part not in s:
            return None
        s = s[part]
    return s


def _cell(s: dict, key: str, fmt: str) -> str:
    value = _get(s, key)
    if value is None:
        return "-"
    if fmt != "pct":
        return fmt.format(value)
    ci = _get(s, key + "_ci")
    return f"{100 * value:.0f}" + (f" [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]" if ci else "")


FORMULA_COLUMNS = (
    ("Formula, receding (%)", "formula.receding.satisfied", "pct"),
    ("Formula, episode (%)", "formula.episode.satisfied", "pct"),
)


VACUOUS_COLUMN = ("Formula, vacuous (%)", "formula.vacuous.satisfied", "pct")


def _columns(task: Task, summary: dict | None = None) -> list:
    head, *rest = task.table_columns()  # the task's first column (the paper's) before success
    formula = list(FORMULA_COLUMNS) if summary and any("formula" in s for s in summary.values()) else []
    if summary and any("vacuous" in s.get("formula", {}) for s in summary.values()):
        formula.append(VACUOUS_COLUMN)
    return [head, ("Success (%)", "success", "pct"), *formula, *rest, ("Chunk (ms)", "chunk_ms", "{:.0f}")]


def markdown_table(summary: dict, task: Task) -> str:
    """The table: rates as percent with their Wilson 95% intervals in brackets."""
    cols = _columns(task, summary)
    rows = ["| Method | Episodes | " + " | ".join(h for h, _, _ in cols) + " | Declined chunks | vs base |",
            "|---|---|" + "---|" * (len(cols) + 2)]
    for m, s in summary.items():
        rows.append(f"| {label(m)} | {s['episodes']} | " + " | ".join(_cell(s, k, f) for _, k, f in cols)
                    + f" | {declined_text(s)} | {_paired(s)} |")
    spec = next((s["formula"]["text"] for s in summary.values() if "formula" in s), None)
    notes = [f"Formula: `{spec}`. Receding: the formula held at every chunk start over the next executed "
             "states; episode: over the whole span to success (README, 'Scoring')."] if spec else []
    notes += ["Rates: percent of episodes [Wilson 95% interval]. vs base: seeds fixed/broken against the "
              "base policy on the same seeds, exact McNemar p (formula's receding reading; success)."]
    if any("vacuous" in s.get("formula", {}) for s in summary.values()):
        notes.append("Vacuous: satisfied only because every implication's antecedent never held (or every until's "
                     "right side held at once); in vs base, 'vacuous: -k' counts the seeds that became vacuous, "
                     "and VACUITY ROSE marks a row where more did than stopped (exact McNemar p < 0.1).")
    note = task.table_note()
    return "\n".join(rows + [""] + notes + ([note] if note else []))


def _paired(s: dict) -> str:
    v = s.get("vs_base")
    if not v:
        return "-"
    parts = [f"{k}: +{c['fixed']}/-{c['broke']} p={c['p']:.2g}"
             for k, c in (("formula", v.get("formula")), ("success", v["success"]), ("vacuous", v.get("vacuity"))) if c]
    if vacuity_rose(v):
        parts.append("VACUITY ROSE")
    return "; ".join(parts)


def vacuity_rose(paired: dict) -> bool:
    """More seeds became satisfied only vacuously against base than stopped, exact McNemar p < 0.1."""
    c = (paired or {}).get("vacuity")
    return bool(c and c["broke"] > c["fixed"] and c["p"] < 0.1)


def write_report(episodes: list[dict], task: Task, out_dir, spec: str | None = None) -> dict:
    out_dir = Path(out_dir)
    summary = summarize(episodes, task, spec)
    (out_dir / "summary.json").write_text(jsonio.dumps(summary, indent=1))
    (out_dir / "table.md").write_text(markdown_table(summary, task) + "\n")
    keys = ["episodes"] + [k for _, k, _ in _columns(task, summary)] + ["guidance_share", "declined_chunks", "declined_progress", "budgeted_chunks", "conflict_episodes"]
    with open(out_dir / "table.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", *keys])
        for m, s in summary.items():
            w.writerow([m, *[_get(s, k) for k in keys]])
    plot_robustness(episodes, summary, out_dir / "robustness_per_chunk.png")
    plot_table(summary, task, out_dir / "table.png")
    task.plots(episodes, summary, out_dir)
    return summary


def plot_robustness(episodes: list[dict], summary: dict, path) -> None:
    """Predicted robustness per chunk (guided and ranked methods): the policy's own chunk and
    the executed one, in signal scales (the formula's own units with --no-normalize)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 3.8))
    ax = fig.subplots()
    methods = [m for m in summary if m != "base"]
    for m in methods:
        chunks = [c for e in episodes if e["method"] == m for c in e["chunks"] if c.get("guided", True)]
        first = np.array([c["rho_first"] for c in chunks], float)
        final = np.array([c["rho_final"] for c in chunks], float)
        both = np.concatenate([first, final])
        both = both[np.isfinite(both)]
        if not len(both):
            continue
        lo, hi = np.percentile(both, [1, 99])
        bins = np.linspace(lo, hi if hi > lo else lo + 1, 41)
        ax.hist(np.clip(first, bins[0], bins[-1]), bins=bins, histtype="step", label=f"{m}: policy's own")
        ax.hist(np.clip(final, bins[0], bins[-1]), bins=bins, histtype="step", lw=2, label=f"{m}: executed")
    ax.set_xlabel("predicted robustness of a chunk (signal scales), 1-99% range")
    ax.set_ylabel("chunks")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no guided or ranked method in this run", ha="center", va="center", transform=ax.transAxes)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def plot_table(summary: dict, task: Task, path) -> None:
    """The table's columns as bars, one panel each."""
    from matplotlib.figure import Figure

    cols = _columns(task, summary)[:-1]
    methods = list(summary)
    fig = Figure(figsize=(3.3 * len(cols), 3.2))
    axes = fig.subplots(1, len(cols), squeeze=False)
    for ax, (title, key, fmt) in zip(axes[0], cols):
        scale = 100 if fmt == "pct" else 1
        vals = [_get(summary[m], key) for m in methods]
        vals = [np.nan if v is None else scale * v for v in vals]
        cis = [_get(summary[m], key + "_ci") for m in methods]
        err = None
        if fmt == "pct" and all(cis):  # the Wilson intervals as error bars
            err = np.array([[v - 100 * c[0], 100 * c[1] - v] for v, c in zip(vals, cis)]).T
        ax.bar(range(len(methods)), vals, yerr=err, capsize=3)
        ax.set_xticks(range(len(methods)), methods, rotation=20, fontsize=8)
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def rebuild_report(run_dir, out_dir) -> tuple[dict, Task]:
    """A finished run's tables and plots written again into ``out_dir`` from what the run keeps
    (``setup.json`` and ``episodes.jsonl``, plain or packed), with its own task and formula:
    the figures of a committed run are rebuilt, not committed. Returns (the summary, the task)."""
    from eval.store import exists, read_episodes
    from eval.tasks import get_task, names

    run_dir, out_dir = Path(run_dir), Path(out_dir)
    where = run_dir / "setup.json"
    if not exists(run_dir / "episodes.jsonl"):
        raise ValueError(f"{run_dir} holds no episodes.jsonl(.gz): not a run folder")
    try:
        setup = json.loads(where.read_text())
        config = setup["config"]
        task_name, spec = config["task"], config["spec"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{where} does not say which task and formula the run had ({type(e).__name__}): "
                         "no report") from None
    if task_name not in names():
        raise ValueError(f"{where}: unknown task {task_name!r}; tasks: {', '.join(names())}")
    episodes = read_episodes(run_dir / "episodes.jsonl")
    if not episodes:
        raise ValueError(f"{run_dir}: no finished episode to report")
    out_dir.mkdir(parents=True, exist_ok=True)
    task = get_task(task_name)
    return write_report(episodes, task, out_dir, spec=spec), task
