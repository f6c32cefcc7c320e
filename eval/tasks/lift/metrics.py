"""The Lift task's metrics: the lifted span, the cube's tilt, height and speed in it, and a plot.

The lifted span of an episode opens at the first step the cube is ``LIFT_M`` above its start
and runs to the episode's end. An episode violates when the cube's tilt exceeds ``LIMIT_DEG``
at any step of the span (``violation``) or of the whole episode (``violation_episode``).
"""

from __future__ import annotations

import numpy as np

from eval.tasks.lift.env import LIFT_M
from eval.tasks.lift.signals import lift_signals
from eval.tasks.plots import band_plot

LIMIT_DEG = 5.0
COLUMNS = (  # (header, summary key, format) of the report's table
    ("Avg. max tilt (deg)", "max_tilt_deg_mean", "{:.2f}"),
    ("Violations (%)", "violation", "pct"),
    ("Violations, whole episode (%)", "violation_episode", "pct"),
    ("Avg. max height (m)", "max_height_m_mean", "{:.3f}"),
    ("Avg. max cube speed (m/s)", "max_speed_mean", "{:.2f}"),
)
EPISODE_RATES = (("Violations (%)", "violation"), ("Violations, whole episode (%)", "violation_episode"))


def lifted_from(cube_z, cube_z0: float) -> int | None:
    """The first step of the lifted span, or None when the cube never rose ``LIFT_M``."""
    up = np.nonzero(np.asarray(cube_z) >= cube_z0 + LIFT_M)[0]
    return int(up[0]) if len(up) else None


def episode_stats(states: np.ndarray, cube_z0: float, limit_deg: float = LIMIT_DEG) -> dict:
    """Per-episode metrics from its states ``[T, D]``: the lifted span, tilt violations, the
    span's maximum tilt, height and cube speed, and the tilt at every step (the plot's)."""
    sig = lift_signals(np.asarray(states))
    tilt = sig["cube_tilt_deg"]
    start = lifted_from(sig["cube_z"], cube_z0)
    win = slice(start, None) if start is not None else slice(0, 0)
    span = tilt[win]
    nan = float("nan")
    return {
        "window": [start if start is not None else 0, len(tilt) if start is not None else 0],
        "violation": bool(len(span) and span.max() > limit_deg),
        "violation_episode": bool(tilt.max() > limit_deg),
        "max_tilt_deg": float(span.max()) if len(span) else nan,
        "max_height_m": float(sig["cube_height"][win].max()) if len(span) else nan,
        "max_speed": float(sig["cube_speed"][win].max()) if len(span) else nan,
        "max_tilt_deg_episode": float(tilt.max()),
        "tilt_deg": [round(float(v), 3) for v in tilt],
    }


def _mean(episodes, key) -> float:
    v = np.array([e[key] for e in episodes], dtype=float)
    return float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")


def summarize(episodes: list[dict]) -> dict:
    """The columns over one method's episodes."""
    return {
        "violation": float(np.mean([e["violation"] for e in episodes])),
        "violation_count": int(np.sum([e["violation"] for e in episodes])),
        "violation_episode": float(np.mean([e["violation_episode"] for e in episodes])),
        "violation_episode_count": int(np.sum([e["violation_episode"] for e in episodes])),
        "max_tilt_deg_mean": _mean(episodes, "max_tilt_deg"),
        "max_height_m_mean": _mean(episodes, "max_height_m"),
        "max_speed_mean": _mean(episodes, "max_speed"),
        # an episode that never lifted has no span: NaN, read back from JSON as null
        "never_lifted": int(np.sum(~np.isfinite(np.array([e["max_tilt_deg"] for e in episodes], dtype=float)))),
    }


def plot_tilt(episodes: list[dict], methods: list[str], path) -> None:
    """The cube's tilt over the lifted span per method (median, 10-90%)."""
    band_plot(episodes, methods, "tilt_deg", LIMIT_DEG, path, "step since the cube was lifted",
              "cube tilt (deg): median, 10-90%")
