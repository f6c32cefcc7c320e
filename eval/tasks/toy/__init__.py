"""The toy task: a point mass reaching a goal (see ``task.py``)."""

from eval.tasks.toy.task import TASK

__all__ = ["TASK"]
