"""The Can task's metrics: the transport window, the paper's tilt columns, its plot.

The transport window of an episode opens at the first step the can is ``LIFT_M`` above its
initial height and closes when it first enters the target bin region (or at the episode's
end). An episode violates when the tilt exceeds ``LIMIT_DEG`` at any step of the window
(``violation``) or of the whole episode (``violation_episode``); "Avg. tilt" is the mean over
episodes of the window's maximum tilt (the paper's column).
"""

from __future__ import annotations

import numpy as np

from eval.tasks.can.env import LIFT_M
from eval.tasks.can.signals import can_signals
from eval.tasks.plots import band_plot

LIMIT_DEG = 5.0
PAPER = {  # the paper's Can result, 50 rollouts
    "base": {"max_tilt_deg_mean": 8.51, "success": 1.00, "violation": 0.84},
    "rank": {"max_tilt_deg_mean": 8.42, "success": 0.98, "violation": 0.82},
    "guided": {"max_tilt_deg_mean": 1.93, "success": 1.00, "violation": 0.04},
}
COLUMNS = (  # (header, summary key, format) of the report's table
    ("Avg. tilt (deg)", "max_tilt_deg_mean", "{:.2f}"),
    ("Violations (%)", "violation", "pct"),
    ("Violations, whole episode (%)", "violation_episode", "pct"),
    ("Mean tilt (deg)", "tilt_deg_mean", "{:.2f}"),
)
# (header, key) of episode_tilt_stats' booleans, rated with intervals in the suite's table
EPISODE_RATES = (("Violations (%)", "violation"), ("Violations, whole episode (%)", "violation_episode"))


def transport_window(can_z, in_bin, can_z0: float) -> tuple[int, int]:
    """[start, end) of the transport window of one episode; (0, 0) when the can was never lifted."""
    can_z = np.asarray(can_z)
    in_bin = np.asarray(in_bin, dtype=bool)
    lifted = np.nonzero(can_z >= can_z0 + LIFT_M)[0]
    if len(lifted) == 0:
        return 0, 0
    start = int(lifted[0])
    entered = np.nonzero(in_bin[start:])[0]
    end = start + int(entered[0]) if len(entered) else len(can_z)
    return start, end


def episode_tilt_stats(states: np.ndarray, in_bin, can_z0: float, limit_deg: float = LIMIT_DEG) -> dict:
    """Per-episode tilt metrics from its states ``[T, D]``: window, violations, max and mean
    tilt, and the tilt at every step (``tilt_deg``, for the plots)."""
    sig = can_signals(np.asarray(states))
    tilt = sig["can_tilt_deg"]
    start, end = transport_window(sig["can_z"], in_bin, can_z0)
    win = tilt[start:end]
    return {
        "window": [start, end],
        "violation": bool(len(win) and win.max() > limit_deg),
        "violation_episode": bool(tilt.max() > limit_deg),
        "max_tilt_deg": float(win.max()) if len(win) else float("nan"),
        "tilt_deg_mean": float(win.mean()) if len(win) else float("nan"),
        "max_tilt_deg_episode": float(tilt.max()),
        "tilt_deg": [round(float(v), 3) for v in tilt],
    }


def summarize(episodes: list[dict]) -> dict:
    """The tilt columns over one method's episodes."""
    mt = np.array([e["max_tilt_deg"] for e in episodes], dtype=float)
    return {
        "violation": float(np.mean([e["violation"] for e in episodes])),
        "violation_count": int(np.sum([e["violation"] for e in episodes])),
        "violation_episode": float(np.mean([e["violation_episode"] for e in episodes])),
        "violation_episode_count": int(np.sum([e["violation_episode"] for e in episodes])),
        "max_tilt_deg_mean": float(np.nanmean(mt)) if np.isfinite(mt).any() else float("nan"),
        "tilt_deg_mean": float(np.nanmean(np.array([e["tilt_deg_mean"] for e in episodes], dtype=float))),
        "no_transport": int(np.sum(~np.isfinite(mt))),
    }


def paper_line() -> str:
    labels = {"base": "Base policy", "rank": "Sample & rank", "guided": "Guidance"}
    return "The paper (50 rollouts): " + "; ".join(
        f"{labels[k]} {v['max_tilt_deg_mean']} deg, {100 * v['success']:.0f}% success, {100 * v['violation']:.0f}% violations"
        for k, v in PAPER.items())


def plot_tilt(episodes: list[dict], methods: list[str], path) -> None:
    """Tilt over time per method (median, 10-90%), aligned at the transport window's start."""
    band_plot(episodes, methods, "tilt_deg", LIMIT_DEG, path, "step since the can was lifted",
              "can tilt (deg): median, 10-90%", "while at least a quarter of the episodes are still in transport")
