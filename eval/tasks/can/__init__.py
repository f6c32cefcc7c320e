"""robosuite's PickPlaceCan: environment, signals, demonstrator, demonstrations, scene export,
metrics (see ``task.py`` for what the task hands the harness)."""

from eval.tasks.can.task import TASK

__all__ = ["TASK"]
