"""Open-loop prediction error of world models on held-out windows, per prediction step."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch

from learned_wm.model import WorldModel
from learned_wm.train import state_windows


@torch.no_grad()
def prediction_errors(wm: WorldModel, states, actions, signal_fn: Callable, signals: tuple, groups: dict | None = None,
                      horizon: int | None = None, contact: Callable | None = None, windows: str = "all") -> dict:
    """Roll ``wm`` open-loop from every window start of the given episodes.

    Returns per-step arrays ``[H]`` of the median and 90th percentile of the absolute error
    of each signal in ``signals``, and of the Euclidean error of each group of ``groups``
    (name -> signal names, e.g. a position's x, y, z), plus their values at the last step.
    ``windows``: 'all', or only those with ('contact') or without ('no-contact') a state where
    the task's ``contact`` (states [T, D] -> bool [T]) holds.
    """
    H = horizon or wm.config.horizon
    if windows == "all":
        S, A = state_windows(states, actions, H)
    else:
        if windows not in ("contact", "no-contact") or contact is None:
            raise ValueError(f"windows must be 'all', or 'contact' / 'no-contact' with the task's contact test, got {windows!r}")
        S, A, touching = state_windows(states, actions, H, [contact(x) for x in states])
        keep = touching if windows == "contact" else ~touching
        S, A = S[keep], A[keep]
        if not len(S):
            raise ValueError(f"no {windows} window in the data")
    preds = torch.cat([wm.rollout(S[i:i + 4096, 0], A[i:i + 4096]) for i in range(0, len(S), 4096)])
    p, t = signal_fn(preds), signal_fn(S[:, 1:])
    out: dict[str, Any] = {"windows": len(S), "horizon": H}
    errs = {name: (p[name] - t[name]).abs().numpy() for name in signals}
    for group, names in (groups or {}).items():
        errs[group] = torch.sqrt(sum((p[n] - t[n]) ** 2 for n in names)).numpy()
    for name, e in errs.items():  # e: [N, H]
        out[name] = {
            "median_per_step": np.median(e, 0).tolist(),
            "p90_per_step": np.percentile(e, 90, 0).tolist(),
            "median_at_H": float(np.median(e[:, -1])),
            "p90_at_H": float(np.percentile(e[:, -1], 90)),
            "median_all": float(np.median(e)),
            "p90_all": float(np.percentile(e, 90)),
        }
    return out


def plot_errors(reports: dict, path, panels: tuple) -> None:
    """reports: label -> prediction_errors(...) output; panels: ((key, unit, scale), ...), one
    panel each (a signal's or a group's error, times ``scale`` in ``unit``)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.5 * len(panels), 3.5))
    axes = fig.subplots(1, len(panels), squeeze=False)
    for ax, (key, unit, scale) in zip(axes[0], panels):
        for label, r in reports.items():
            steps = np.arange(1, r["horizon"] + 1)
            ax.plot(steps, np.array(r[key]["median_per_step"]) * scale, "-", label=f"{label} median")
            ax.plot(steps, np.array(r[key]["p90_per_step"]) * scale, "--", label=f"{label} p90")
        ax.set_xlabel("prediction step")
        ax.set_ylabel(f"error ({unit})")
        ax.set_title(key)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
