"""The Lift task behind the ``Task`` protocol (``diffsim_guide.types.Task``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from eval.tasks.demo_tools import parse_weights
from eval.tasks.lift import metrics
from eval.tasks.lift.env import LIFT_M
from eval.tasks.lift.signals import SIGNAL_TABLE, SLICES, STATE_DIM, STATE_LAYOUT, WM_MODELED, lift_signals
from eval.tasks.signal_ops import angle_between, hand_way

CONTACT_M = 0.05  # the grasp: the hand within this distance of the cube's centre (the world model's weighting)
REST_HEIGHT_M = 0.021  # cube_height of the cube resting on the table
# The task's progress (``LiftTask.progress``): the way left to robosuite's success, in metres.
SUCCESS_HEIGHT_M = 0.04  # robosuite's success: the cube's centre this far above the table top
GRASP_M = 0.05  # closing the hand on the cube counts as this much of the way
OPEN_WIDTH_M, HELD_WIDTH_M = 0.08, 0.042  # gripper_width open, and closed on the cube (the demonstrations)


def parse_mixture(text: str) -> dict:
    """'gentle=0.4,swing=0.6' -> {'gentle': 0.4, 'swing': 0.6} (the lifter's mode weights)."""
    return parse_weights(text, "gentle=0.4,swing=0.6")


class LiftTask:
    """robosuite's Lift: Panda, OSC_POSE, 20 Hz; lift the cube, and say how."""

    name = "lift"
    action_dim = 7
    state_dim = STATE_DIM
    state_layout = STATE_LAYOUT
    obs_keys = ("object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")  # robomimic's low-dim Lift
    signal_table = SIGNAL_TABLE
    frozen_action_dims = (6,)  # the gripper: robosuite thresholds it, its gradient is zero
    wm_modeled = WM_MODELED
    default_spec = "G(cube_tilt_deg < 5)"
    phases = ("lifted",)
    horizon_steps = 300
    prediction_horizon = 16
    steps_after_success = 40  # robosuite's success comes 2 cm up; the lift goes on to its height
    span_after_success = 40  # and the formulas score all of it: the swing happens after that success
    eval_seed_base = 10_000_000_000  # disjoint from every demonstration seed (eval.tasks.lift.demos)
    rollout_seed_base = 20_000_000_000
    default_policy = "checkpoints/lift/policy.pt"
    default_wm = "checkpoints/lift/wm.pt"
    default_data = "runs/lift/demos.hdf5"
    default_valid_data = "data/lift/valid.hdf5"  # the validation demonstrations, without sim states
    fidelity_keys = ("cube_pos_m", "cube_rot_rad", "eef_pos_m", "eef_rot_rad")
    comparison_phases = ("free", "grasped", "lifted")
    camera = "agentview"  # robosuite's front view of the table (the videos)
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

    def summarize(self, episodes: list[dict]) -> dict:
        return metrics.summarize(episodes)

    def table_columns(self) -> tuple:
        return metrics.COLUMNS

    def episode_rates(self) -> tuple:
        return metrics.EPISODE_RATES

    def table_note(self) -> str:
        return ("Lifted span: from the first step the cube is 1 cm above its start to the episode's end "
                f"({self.steps_after_success} steps after robosuite's success).")

    def plots(self, episodes: list[dict], summary: dict, out_dir) -> None:
        metrics.plot_tilt(episodes, list(summary), Path(out_dir) / "tilt_over_time.png")

    def pose_deviation(self, a: np.ndarray, b: np.ndarray) -> dict:
        """States [H, D] x2 -> per step deviations [H] of the cube's and the end effector's pose."""
        oa, ob = a[:, SLICES["object"]], b[:, SLICES["object"]]
        return {
            "cube_pos_m": np.abs(oa[:, :3] - ob[:, :3]).max(1),
            "cube_rot_rad": angle_between(oa[:, 3:7], ob[:, 3:7]),
            "eef_pos_m": np.abs(a[:, SLICES["robot0_eef_pos"]] - b[:, SLICES["robot0_eef_pos"]]).max(1),
            "eef_rot_rad": angle_between(a[:, SLICES["robot0_eef_quat"]], b[:, SLICES["robot0_eef_quat"]]),
        }

    def add_demo_arguments(self, group) -> None:
        group.add_argument("--mixture", type=parse_mixture, default=None,
                           help="mode weights of the lifter, e.g. 'gentle=0.4,swing=0.6' (the default): a slow, low, "
                           "level lift against a fast, high lift that swings left and rolls the cube")

    def demo_options(self, args) -> dict:
        return {} if args.mixture is None else {"mixture": args.mixture}

    def generate_demos(self, num: int, out, seed: int = 0, workers: int = 1, **options) -> dict:
        from eval.tasks.lift.demos import generate

        return generate(num, out, seed=seed, workers=workers, **options)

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
