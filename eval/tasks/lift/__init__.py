"""robosuite's Lift (``eval/tasks/README.md`` says what a task provides)."""

from eval.tasks.lift.task import TASK

__all__ = ["TASK"]
