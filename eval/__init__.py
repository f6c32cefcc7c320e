"""The experiment over any task: the command line (``eval.cli``), the episode runner, scoring by
the formula, reports and plots, on-policy rollouts, the fidelity check, the gradient comparison and
robomimic IO. Each task is a folder under ``eval/tasks/`` (its README says what a task provides);
the runner and the reports reach it only through the ``Task`` protocol (``diffsim_guide.types``).
"""
