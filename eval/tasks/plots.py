"""Plots the tasks' metrics share."""

from __future__ import annotations

import numpy as np


def band_plot(episodes: list[dict], methods: list[str], key: str, limit: float, path, xlabel: str, ylabel: str,
              title: str = "") -> None:
    """Per method, the median and 10-90% band of ``episode[key][start:end]`` over the episodes'
    ``window`` (aligned at its start), where at least a quarter of them remain; a dashed line at
    ``limit``."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 3.8))
    ax = fig.subplots()
    for m in methods:
        traces = [np.array(e[key][e["window"][0]:e["window"][1]]) for e in episodes
                  if e["method"] == m and e["window"][1] > e["window"][0]]
        if not traces:
            continue
        M = np.full((len(traces), max(len(t) for t in traces)), np.nan)
        for i, t in enumerate(traces):
            M[i, : len(t)] = t
        M = M[:, np.isfinite(M).sum(0) >= max(1, len(traces) // 4)]
        x = np.arange(M.shape[1])
        ax.plot(x, np.nanmedian(M, 0), label=m)
        ax.fill_between(x, np.nanpercentile(M, 10, 0), np.nanpercentile(M, 90, 0), alpha=0.2)
    ax.axhline(limit, color="k", ls="--", lw=1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
