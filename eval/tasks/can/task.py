"""The Can task behind the ``Task`` protocol (``diffsim_guide.types.Task``)."""

from __future__ import annotations

import numpy as np
import torch

from eval.tasks.can import metrics
from eval.tasks.can import signals as can_signals_module
from eval.tasks.can.demonstrator import DEFAULT_MIXTURE
from eval.tasks.can.env import LIFT_M
from eval.tasks.can.signals import (
    BIN_HIGH,
    BIN_LOW,
    TABLE_Z,
    can_signals,
)
from eval.tasks.demo_tools import mixture_type
from eval.tasks.robosuite_task import RobosuiteTask
from eval.tasks.signal_ops import hand_way

CONTACT_M = 0.05  # the grasp: the hand within this distance of the can's centre (the world model's weighting)
REST_HEIGHT_M = 0.04  # can_height of the can standing on the floor of a bin
APPROACH_M = 0.10  # phase_of's approach: the hand within this distance of the can, not grasping
# The task's progress (``CanTask.progress``): the way left to robosuite's success, in metres.
GRASP_M = 0.05  # closing the hand on the can counts as this much of the way
OPEN_WIDTH_M, HELD_WIDTH_M = 0.08, 0.05  # gripper_width open, and closed on the can (the demonstrations)
CLEAR_M = 0.13  # can_height that carries the can over the bins' walls (0.08 high; the can's base 4 cm below)
CARRY_M = 1.0  # the carry ahead of a can below the clearance (more than any start's way to the target region)
WALL_INSET_M = 0.04  # the can's radius and a margin: lowered inside the target region by this much
IN_BIN_M = BIN_HIGH[2] - TABLE_Z  # can_height below which the can over the region is in the bin (robosuite)
RELEASE_M = 0.0424  # robosuite counts success once the hand is this far from the can (r_reach < 0.6)


def over_target_bin(xy: np.ndarray) -> np.ndarray:
    """xy [..., 2] -> whether it lies over robosuite's target region for the can (release)."""
    return over_target_bin_xy(xy[..., 0], xy[..., 1])


def over_target_bin_xy(x, y):
    """can_x, can_y [...] (numpy or torch) -> whether they lie over robosuite's target region."""
    return (x > BIN_LOW[0]) & (x < BIN_HIGH[0]) & (y > BIN_LOW[1]) & (y < BIN_HIGH[1])


class CanTask(RobosuiteTask, signals=can_signals_module):
    """robosuite's PickPlaceCan: keep the can upright while carrying it to the target bin."""

    name = "can"
    metrics = metrics
    default_spec = "G(can_tilt_deg < 5)"
    phases = ("transport",)
    horizon_steps = 500  # robomimic's Can mh horizon
    steps_after_success = 10  # the transport window is over by then
    span_after_success = 0  # the formulas are scored up to the can's arrival in the bin
    default_policy = "checkpoints/policy.pt"
    default_wm = "checkpoints/wm.pt"
    default_data = "runs/can/demos.hdf5"  # where demos writes (the shipped checkpoints: data/can_multimodal.hdf5)
    default_valid_data = "data/can_valid.hdf5"  # the 20 validation demonstrations, without sim states
    fidelity_keys = ("can_pos_m", "can_rot_rad", "eef_pos_m", "eef_rot_rad")
    comparison_phases = ("free", "approach", "grasp", "transport", "release")  # phase_of's answers
    progress_signals = ("can_eef_dist", "gripper_width", "can_x", "can_y", "can_height")
    progress_definition = ("-(metres left to success), phase by phase: reach and close on the can (the grasp "
                           f"counts {GRASP_M} m), lift it to can_height {CLEAR_M} (the carry counts {CARRY_M} m until "
                           "then), carry it over the target region, lower it into the bin, move the hand "
                           f"{RELEASE_M} m away; 0 from success on")

    def make_env(self):
        from eval.tasks.can.env import CanEnv

        return CanEnv()

    def signals(self, states, prev=None) -> dict:
        return can_signals(states, prev)

    def progress(self, signals: dict):
        """Minus the way left to success, in metres: 0 where robosuite counts success (the can in
        the target bin, the hand away from it), lower before. The phases come in order (reach and
        grasp, lift over the walls, carry, lower, release), and a move gains only within the phase
        reached: a can carried across below the walls' clearance (into a wall) gains nothing, nor
        does a can held high over the bin or a hand that hovers. Numpy or torch, [..., T]."""
        lib = torch if isinstance(signals["can_height"], torch.Tensor) else np
        dist, height = signals["can_eef_dist"], signals["can_height"]
        x, y = signals["can_x"], signals["can_y"]
        # horizontal way to the target region, inset from its walls (0 over its inner part)
        dx = lib.clip(BIN_LOW[0] + WALL_INSET_M - x, 0.0, None) + lib.clip(x - BIN_HIGH[0] + WALL_INSET_M, 0.0, None)
        dy = lib.clip(BIN_LOW[1] + WALL_INSET_M - y, 0.0, None) + lib.clip(y - BIN_HIGH[1] + WALL_INSET_M, 0.0, None)
        over = (dx <= 0.0) & (dy <= 0.0)
        across = lib.where(over, 0.0 * dx, lib.sqrt(dx**2 + dy**2 + 1e-12))
        hand = hand_way(dist, signals["gripper_width"], OPEN_WIDTH_M, HELD_WIDTH_M, CONTACT_M, GRASP_M)
        # over the region: down into the bin; lifted clear of the walls: across, then down; below
        # the clearance elsewhere: up to it, with the whole carry (CARRY_M) still ahead
        down = lib.clip(height - IN_BIN_M, 0.0, None)
        lifted = height >= CLEAR_M
        way = lib.where(over, down, lib.where(lifted, across + down,
                                              CLEAR_M - height + CARRY_M + (CLEAR_M - IN_BIN_M)))
        in_bin = over_target_bin_xy(x, y) & (height < IN_BIN_M)
        left = lib.where(in_bin, lib.clip(RELEASE_M - dist, 0.0, None), hand + way + RELEASE_M)
        return -left

    def contact(self, states):
        """Where contact begins and ends: the grasp (the hand within ``CONTACT_M`` of the can's
        centre, the can not yet lifted ``LIFT_M`` off the floor) and the release (the can over
        the target bin)."""
        sig = can_signals(states)
        resting = sig["can_height"] < REST_HEIGHT_M + LIFT_M
        over_bin = over_target_bin(np.stack([sig["can_x"], sig["can_y"]], -1))
        return ((sig["can_eef_dist"] < CONTACT_M) & resting) | over_bin

    def episode_metrics(self, states: np.ndarray, env) -> dict:
        return metrics.episode_tilt_stats(states, env.in_bin, env.can_z0)

    def table_note(self) -> str:
        return metrics.paper_line()

    def add_demo_arguments(self, group) -> None:
        """The scripted demonstrator's options of ``diffsim-guide demos``: its mixture and DART noise."""
        group.add_argument("--mixture", type=mixture_type(DEFAULT_MIXTURE), default=None,
                           help="mode weights, e.g. 'upright=0.25,tilt=0.75' (the default)")
        group.add_argument("--noise-pos", type=float, default=0.0,
                           help="DART: std of Gaussian offsets on the executed translation actions (action units; 0.1 = "
                           "5 mm) while the expert reaches for the can (a quarter of it, horizontal only, in the final "
                           "descent); the expert's own action is stored as expert_actions, which train-policy learns "
                           "(default 0)")
        group.add_argument("--noise-rot", type=float, default=0.0,
                           help="the same on the rotation actions (0.02 = 0.6 deg; default 0)")
        group.add_argument("--noise-hold", type=int, default=8,
                           help="steps each noise draw is held (default 8, one executed chunk)")
        group.add_argument("--noise-gap", type=int, default=24,
                           help="clean steps after each held draw, the expert's recovery (default 24; train-policy "
                           "learns from the windows whose prediction-horizon steps are all clean)")

    def demo_options(self, args) -> dict:
        """``generate_demos``' options from the parsed ``demos`` arguments."""
        options = {}
        if args.mixture is not None:
            options["mixture"] = args.mixture
        if (args.noise_pos, args.noise_rot) != (0.0, 0.0):
            from eval.tasks.can.demos import DemoNoise

            options["noise"] = DemoNoise(pos=args.noise_pos, rot=args.noise_rot, hold=args.noise_hold, gap=args.noise_gap)
        return options

    def phase_of(self, env) -> str:
        """The phase of a live state, for the gradient comparison: ``free`` (the hand away from
        the can), ``approach`` (within 10 cm of it, open), ``grasp`` (the fingers closing on it,
        not yet lifted), ``transport`` (lifted, not over the target bin) or ``release`` (the can
        over or in the target bin)."""
        o = env.obs()
        can, eef = np.asarray(o["Can_pos"]), np.asarray(o["robot0_eef_pos"])
        width = o["robot0_gripper_qpos"][0] - o["robot0_gripper_qpos"][1]
        dist = np.linalg.norm(can - eef)
        if over_target_bin(can[:2]):
            return "release"
        if can[2] >= env.can_z0 + LIFT_M:
            return "transport"
        if dist < 0.03 and width < 0.075:
            return "grasp"
        return "approach" if dist < APPROACH_M else "free"


TASK = CanTask()
