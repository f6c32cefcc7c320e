"""What the robosuite tasks share behind the ``Task`` protocol (``diffsim_guide.types.Task``).

A task here is a Panda under robosuite's OSC_POSE controller at 20 Hz, observed through
robomimic's low-dim keys (``eval.tasks.robomimic.low_dim_layout``), with one object whose pose
the fidelity check and the gradient comparison follow. ``RobosuiteTask`` holds those facts and
the methods that follow from them; a task's class (``eval/tasks/can/task.py``,
``eval/tasks/lift/task.py``) adds only what differs: its environment, signals, progress,
contact, phases, metrics module and demonstrator.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType

import numpy as np

from eval.tasks.signal_ops import angle_between


class RobosuiteTask:
    """The shared part of a robosuite task; ``class T(RobosuiteTask, signals=module)`` takes the
    state layout, its slices, the signal table and the world model's entries from the task's
    signals module (``STATE_LAYOUT``, ``STATE_DIM``, ``SLICES``, ``SIGNAL_TABLE``, ``WM_MODELED``)."""

    name: str
    state_layout: tuple[tuple[str, int], ...]
    state_dim: int
    slices: dict[str, slice]  # the state layout's slices (the object's position and quaternion first)
    signal_table: tuple
    wm_modeled: tuple[int, ...]
    fidelity_keys: tuple[str, ...]  # (object position, object rotation, eef position, eef rotation)
    metrics: ModuleType  # the task's metrics module: summarize, COLUMNS, EPISODE_RATES, plot_tilt

    action_dim = 7
    obs_keys = ("object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")  # robomimic's low-dim keys
    # robosuite's gripper action goes through sign(): its true gradient is zero, and a guidance
    # step across zero would drop the object. Guidance and the simulator's estimators leave it alone.
    frozen_action_dims = (6,)
    prediction_horizon = 16  # the policy's chunk, the world model's rollout loss, check-sim's chunks
    eval_seed_base = 10_000_000_000  # disjoint from every demonstration seed (the task's demos.py)
    rollout_seed_base = 20_000_000_000  # on-policy data: disjoint from both
    camera = "agentview"  # robosuite's front view (the videos)

    def __init_subclass__(cls, signals: ModuleType | None = None, **kwargs):
        super().__init_subclass__(**kwargs)
        if signals is not None:
            cls.state_layout, cls.state_dim, cls.slices = signals.STATE_LAYOUT, signals.STATE_DIM, signals.SLICES
            cls.signal_table, cls.wm_modeled = signals.SIGNAL_TABLE, signals.WM_MODELED

    def summarize(self, episodes: list[dict]) -> dict:
        return self.metrics.summarize(episodes)

    def table_columns(self) -> tuple:
        return self.metrics.COLUMNS

    def episode_rates(self) -> tuple:
        return self.metrics.EPISODE_RATES

    def plots(self, episodes: list[dict], summary: dict, out_dir) -> None:
        self.metrics.plot_tilt(episodes, list(summary), Path(out_dir) / "tilt_over_time.png")

    def pose_deviation(self, a: np.ndarray, b: np.ndarray) -> dict:
        """States [H, D] x2 -> per step deviations [H] of the object's and the end effector's
        pose, under ``fidelity_keys``."""
        obj_a, obj_b = a[:, self.slices["object"]], b[:, self.slices["object"]]
        eef, quat = self.slices["robot0_eef_pos"], self.slices["robot0_eef_quat"]
        pos_key, rot_key, eef_key, eef_rot_key = self.fidelity_keys
        return {
            pos_key: np.abs(obj_a[:, :3] - obj_b[:, :3]).max(1),
            rot_key: angle_between(obj_a[:, 3:7], obj_b[:, 3:7]),
            eef_key: np.abs(a[:, eef] - b[:, eef]).max(1),
            eef_rot_key: angle_between(a[:, quat], b[:, quat]),
        }

    def generate_demos(self, num: int, out, seed: int = 0, workers: int = 1, **options) -> dict:
        """The task's scripted demonstrations (``eval/tasks/<name>/demos.py``; options from ``demo_options``)."""
        return importlib.import_module(f"eval.tasks.{self.name}.demos").generate(num, out, seed=seed,
                                                                                 workers=workers, **options)
