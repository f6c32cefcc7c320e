"""The Lift task behind the ``Task`` protocol (``diffsim_guide.types.Task``)."""

from __future__ import annotations

import numpy as np
import torch

from eval.tasks.demo_tools import mixture_type
from eval.tasks.lift import metrics
from eval.tasks.lift import signals as lift_signals_module
from eval.tasks.lift.demonstrator import DEFAULT_MIXTURE
from eval.tasks.lift.env import LIFT_M
from eval.tasks.lift.signals import lift_signals
from eval.tasks.robosuite_task import RobosuiteTask
from eval.tasks.signal_ops import hand_way

CONTACT_M = 0.05  # the grasp: the hand within this distance of the cube's centre (the world model's weighting)
REST_HEIGHT_M = 0.021  # cube_height of the cube resting on the table
# The task's progress (``LiftTask.progress``): the way left to robosuite's success, in metres.
SUCCESS_HEIGHT_M = 0.04  # robosuite's success: the cube's centre this far above the table top
GRASP_M = 0.05  # closing the hand on the cube counts as this much of the way
OPEN_WIDTH_M, HELD_WIDTH_M = 0.08, 0.042  # gripper_width open, and closed on the cube (the demonstrations)


class LiftTask(RobosuiteTask, signals=lift_signals_module):
    """robosuite's Lift: lift the cube, and say how."""

    name = "lift"
    metrics = metrics
    default_spec = "G(cube_tilt_deg < 5)"
    phases = ("lifted",)
    horizon_steps = 300
    steps_after_success = 40  # robosuite's success comes 2 cm up; the lift goes on to its height
    span_after_success = 40  # and the formulas score all of it: the swing happens after that success
    default_policy = "checkpoints/lift/policy.pt"
    default_wm = "checkpoints/lift/wm.pt"
    default_data = "runs/lift/demos.hdf5"
    default_valid_data = "data/lift/valid.hdf5"  # the validation demonstrations, without sim states
    fidelity_keys = ("cube_pos_m", "cube_rot_rad", "eef_pos_m", "eef_rot_rad")
    comparison_phases = ("free", "grasped", "lifted")
    progress_signals = ("cube_eef_dist", "gripper_width", "cube_height")
    progress_definition = ("-(metres left to success): reach and close on the cube (the grasp counts "
                           f"{GRASP_M} m), lift it to cube_height {SUCCESS_HEIGHT_M}; 0 from success on")

    def make_env(self):
        from eval.tasks.lift.env import LiftEnv

        return LiftEnv()

    def signals(self, states, prev=None) -> dict:
        return lift_signals(states, prev)

    def progress(self, signals: dict):
        """Minus the way left to success, in metres: 0 where robosuite counts success (the cube's
        centre ``SUCCESS_HEIGHT_M`` above the table), lower before; lifting higher gains nothing.
        Numpy or torch, [..., T]."""
        lib = torch if isinstance(signals["cube_height"], torch.Tensor) else np
        height = signals["cube_height"]
        hand = hand_way(signals["cube_eef_dist"], signals["gripper_width"], OPEN_WIDTH_M, HELD_WIDTH_M, CONTACT_M,
                        GRASP_M)
        return -lib.where(height > SUCCESS_HEIGHT_M, 0.0 * height, hand + SUCCESS_HEIGHT_M - height)

    def contact(self, states):
        """Where contact begins: the grasp (the hand within ``CONTACT_M`` of the cube's centre,
        the cube not yet lifted ``LIFT_M`` off the table)."""
        sig = lift_signals(states)
        return (sig["cube_eef_dist"] < CONTACT_M) & (sig["cube_height"] < REST_HEIGHT_M + LIFT_M)

    def episode_metrics(self, states: np.ndarray, env) -> dict:
        return metrics.episode_stats(states, env.cube_z0)

    def table_note(self) -> str:
        return ("Lifted span: from the first step the cube is 1 cm above its start to the episode's end "
                f"({self.steps_after_success} steps after robosuite's success).")

    def add_demo_arguments(self, group) -> None:
        group.add_argument("--mixture", type=mixture_type(DEFAULT_MIXTURE), default=None,
                           help="mode weights of the lifter, e.g. 'gentle=0.4,swing=0.6' (the default): a slow, low, "
                           "level lift against a fast, high lift that swings left and rolls the cube")

    def demo_options(self, args) -> dict:
        return {} if args.mixture is None else {"mixture": args.mixture}

    def phase_of(self, env) -> str:
        """The phase of a live state, for the gradient comparison: free, grasped or lifted."""
        o = env.obs()
        cube, eef = np.asarray(o["cube_pos"]), np.asarray(o["robot0_eef_pos"])
        width = o["robot0_gripper_qpos"][0] - o["robot0_gripper_qpos"][1]
        if cube[2] >= env.cube_z0 + LIFT_M:
            return "lifted"
        if np.linalg.norm(cube - eef) < 0.02 and width < 0.06:
            return "grasped"
        return "free"


TASK = LiftTask()
