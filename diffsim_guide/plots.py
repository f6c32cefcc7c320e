"""The training-curve plot every training run writes."""

from __future__ import annotations

import logging

log = logging.getLogger(__name__)


def training_curves(history: dict, path, title: str) -> None:
    """Smoothed training loss and validation loss against step, log scale.

    ``history``: ``step``, ``loss`` and optionally ``valid_step``, ``valid_loss`` (lists)."""
    try:
        from matplotlib.figure import Figure
    except ImportError:  # e.g. on a bare GPU machine: the history is in the .train.json
        log.warning("matplotlib missing: no plot %s", path)
        return

    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    ax.plot(history["step"], history["loss"], label="train (smoothed)")
    if history.get("valid_loss"):
        ax.plot(history["valid_step"], history["valid_loss"], "o-", label="valid")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
