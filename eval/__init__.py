"""The Can task: environment, signals, demonstrator, datasets, episodes, metrics, reports.

This package wires robosuite's PickPlaceCan into the task-agnostic library: it hands the
library the signal function (state vector -> named signals), the scene and the datasets.
"""
