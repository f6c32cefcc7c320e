"""Metrics over episodes, the table (Markdown, CSV, JSON) and plots, for any task.

The generic columns (episodes, success, chunk time, guidance's share) come from the episodes
themselves; the task adds its own (``Task.summarize``, ``Task.table_columns``) and its plots.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from diffsim_guide.types import Task

LABELS = {"base": "Base policy", "rank": "Sample & rank", "guided": "Guidance"}


def summarize(episodes: list[dict], task: Task) -> dict:
    """Per method: episodes, success, chunk_ms, guidance_ms, guidance_share, skipped_nonfinite,
    seeds, and the task's metrics."""
    out = {}
    for m in sorted({e["method"] for e in episodes}, key=_order):
        es = [e for e in episodes if e["method"] == m]
        out[m] = {
            "episodes": len(es),
            "success": float(np.mean([e["success"] for e in es])),
            **task.summarize(es),
            "chunk_ms": float(np.mean([e["chunk_ms"] for e in es])),
            "guidance_ms": float(np.mean([e["guidance_ms"] for e in es])),
            "guidance_share": float(np.sum([e["guidance_ms"] for e in es]) / max(1e-9, np.sum([e["chunk_ms"] for e in es]))),
            "skipped_nonfinite": int(np.sum([e["skipped_nonfinite"] for e in es])),
            "seeds": sorted(e["seed"] for e in es),
        }
    return out


def _order(m: str):
    kind = m.split("-")[0]
    return ({"base": 0, "rank": 1, "guided": 2}.get(kind, 3), m)


def label(method: str) -> str:
    kind, _, dyn = method.partition("-")
    return LABELS.get(kind, method) + (f" ({dyn})" if dyn else "")


def _cell(value, fmt: str) -> str:
    return f"{100 * value:.0f}" if fmt == "pct" else fmt.format(value)


def _columns(task: Task) -> list:
    head, *rest = task.table_columns()  # the task's first column (the paper's) before success
    return [head, ("Success (%)", "success", "pct"), *rest, ("Chunk (ms)", "chunk_ms", "{:.0f}")]


def markdown_table(summary: dict, task: Task) -> str:
    cols = _columns(task)
    rows = ["| Method | Episodes | " + " | ".join(h for h, _, _ in cols) + " |", "|---|---|" + "---|" * len(cols)]
    for m, s in summary.items():
        rows.append(f"| {label(m)} | {s['episodes']} | " + " | ".join(_cell(s[k], f) for _, k, f in cols) + " |")
    note = task.table_note()
    return "\n".join(rows + (["", note] if note else []))


def write_report(episodes: list[dict], task: Task, out_dir) -> dict:
    out_dir = Path(out_dir)
    summary = summarize(episodes, task)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    (out_dir / "table.md").write_text(markdown_table(summary, task) + "\n")
    keys = ["episodes"] + [k for _, k, _ in _columns(task)] + ["guidance_share"]
    with open(out_dir / "table.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", *keys])
        for m, s in summary.items():
            w.writerow([m, *[s[k] for k in keys]])
    plot_robustness(episodes, summary, out_dir / "robustness_per_chunk.png")
    plot_table(summary, task, out_dir / "table.png")
    task.plots(episodes, summary, out_dir)
    return summary


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_robustness(episodes: list[dict], summary: dict, path) -> None:
    """Predicted robustness per chunk (guided and ranked methods): the policy's own chunk and
    the executed one, in the formula's units."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.8))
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
    ax.set_xlabel("predicted robustness of a chunk (formula units), 1-99% range")
    ax.set_ylabel("chunks")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no guided or ranked method in this run", ha="center", va="center", transform=ax.transAxes)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_table(summary: dict, task: Task, path) -> None:
    """The table's columns as bars, one panel each."""
    plt = _pyplot()
    cols = _columns(task)[:-1]
    methods = list(summary)
    fig, axes = plt.subplots(1, len(cols), figsize=(3.3 * len(cols), 3.2), squeeze=False)
    for ax, (title, key, fmt) in zip(axes[0], cols):
        scale = 100 if fmt == "pct" else 1
        ax.bar(range(len(methods)), [scale * summary[m][key] for m in methods])
        ax.set_xticks(range(len(methods)), methods, rotation=20, fontsize=8)
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
