"""Metrics over episodes, the paper's table (Markdown, CSV, JSON) and plots."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

PAPER = {  # the paper's Can result, 50 rollouts
    "base": {"max_tilt_deg_mean": 8.51, "success": 1.00, "violation": 0.84},
    "rank": {"max_tilt_deg_mean": 8.42, "success": 0.98, "violation": 0.82},
    "guided": {"max_tilt_deg_mean": 1.93, "success": 1.00, "violation": 0.04},
}
LABELS = {"base": "Base policy", "rank": "Sample & rank", "guided": "Guidance"}


def summarize(episodes: list[dict]) -> dict:
    """Per method: episodes, success, violation (transport window), violation_episode,
    max_tilt_deg_mean (the paper's Avg. tilt), tilt_deg_mean, chunk_ms, guidance share."""
    out = {}
    for m in sorted({e["method"] for e in episodes}, key=_order):
        es = [e for e in episodes if e["method"] == m]
        mt = np.array([e["max_tilt_deg"] for e in es], dtype=float)
        out[m] = {
            "episodes": len(es),
            "success": float(np.mean([e["success"] for e in es])),
            "violation": float(np.mean([e["violation"] for e in es])),
            "violation_episode": float(np.mean([e["violation_episode"] for e in es])),
            "max_tilt_deg_mean": float(np.nanmean(mt)) if np.isfinite(mt).any() else float("nan"),
            "tilt_deg_mean": float(np.nanmean([e["tilt_deg_mean"] for e in es])),
            "no_transport": int(np.sum(~np.isfinite(mt))),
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


def markdown_table(summary: dict) -> str:
    rows = ["| Method | Episodes | Avg. tilt (deg) | Success (%) | Violations (%) | Violations, whole episode (%) | Mean tilt (deg) | Chunk (ms) |",
            "|---|---|---|---|---|---|---|---|"]
    for m, s in summary.items():
        kind, _, dyn = m.partition("-")
        label = LABELS.get(kind, m) + (f" ({dyn})" if dyn else "")
        rows.append(f"| {label} | {s['episodes']} | {s['max_tilt_deg_mean']:.2f} | {100 * s['success']:.0f} | {100 * s['violation']:.0f} | "
                    f"{100 * s['violation_episode']:.0f} | {s['tilt_deg_mean']:.2f} | {s['chunk_ms']:.0f} |")
    rows += ["", "The paper (50 rollouts): " + "; ".join(
        f"{LABELS[k]} {v['max_tilt_deg_mean']} deg, {100 * v['success']:.0f}% success, {100 * v['violation']:.0f}% violations"
        for k, v in PAPER.items())]
    return "\n".join(rows)


def write_report(episodes: list[dict], out_dir) -> dict:
    out_dir = Path(out_dir)
    summary = summarize(episodes)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1))
    (out_dir / "table.md").write_text(markdown_table(summary) + "\n")
    keys = ["episodes", "success", "violation", "violation_episode", "max_tilt_deg_mean", "tilt_deg_mean", "chunk_ms", "guidance_share"]
    with open(out_dir / "table.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", *keys])
        for m, s in summary.items():
            w.writerow([m, *[s[k] for k in keys]])
    plot_all(episodes, summary, out_dir)
    return summary


def plot_all(episodes, summary, out_dir):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(summary)
    # tilt over time, aligned at the transport window's start
    fig, ax = plt.subplots(figsize=(7, 3.8))
    for m in methods:
        traces = []
        for e in episodes:
            if e["method"] != m or e["window"][1] <= e["window"][0]:
                continue
            a, b = e["window"]
            traces.append(np.array(e["tilt_deg"][a:b]))
        if not traces:
            continue
        L = max(len(t) for t in traces)
        M = np.full((len(traces), L), np.nan)
        for i, t in enumerate(traces):
            M[i, : len(t)] = t
        keep = np.isfinite(M).sum(0) >= max(1, len(traces) // 4)  # steps where a quarter of episodes remain
        M = M[:, keep]
        med, lo, hi = np.nanmedian(M, 0), np.nanpercentile(M, 10, 0), np.nanpercentile(M, 90, 0)
        x = np.arange(M.shape[1])
        ax.plot(x, med, label=m)
        ax.fill_between(x, lo, hi, alpha=0.2)
    ax.axhline(5.0, color="k", ls="--", lw=1)
    ax.set_xlabel("step since the can was lifted")
    ax.set_ylabel("can tilt (deg): median, 10-90%")
    ax.set_title("while at least a quarter of the episodes are still in transport", fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out_dir / "tilt_over_time.png", dpi=120)
    plt.close(fig)

    # robustness per chunk (guided and ranked methods)
    fig, ax = plt.subplots(figsize=(7, 3.8))
    for m in methods:
        if m == "base":
            continue
        first = [c["rho_first"] for e in episodes if e["method"] == m for c in e["chunks"] if c.get("guided", True)]
        final = [c["rho_final"] for e in episodes if e["method"] == m for c in e["chunks"] if c.get("guided", True)]
        bins = np.linspace(-30, 10, 41)
        ax.hist(np.clip(first, -30, 10), bins=bins, histtype="step", label=f"{m}: policy's own")
        ax.hist(np.clip(final, -30, 10), bins=bins, histtype="step", lw=2, label=f"{m}: executed")
    ax.set_xlabel("predicted robustness of a chunk (deg), clipped to [-30, 10]")
    ax.set_ylabel("chunks")
    if any(m != "base" for m in methods):
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no guided or ranked method in this run", ha="center", va="center", transform=ax.transAxes)
    fig.tight_layout()
    fig.savefig(out_dir / "robustness_per_chunk.png", dpi=120)
    plt.close(fig)

    # the table as bars
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.2))
    for ax, key, title, scale in zip(axes, ["max_tilt_deg_mean", "success", "violation"], ["Avg. tilt (deg)", "Success (%)", "Violations (%)"], [1, 100, 100]):
        ax.bar(range(len(methods)), [scale * summary[m][key] for m in methods])
        ax.set_xticks(range(len(methods)), methods, rotation=20, fontsize=8)
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(out_dir / "table.png", dpi=120)
    plt.close(fig)
