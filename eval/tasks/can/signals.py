"""The Can task's state layout, signal table and signal function.

Every dynamics backend (learned model, MuJoCo C, MuJoCo Warp) returns states in the layout
``STATE_LAYOUT`` below and passes them through ``can_signals``, so the STL module sees the
same dictionary from each of them. Works on numpy arrays and torch tensors of shape [..., D],
differentiably for torch. ``SIGNAL_TABLE`` gives each signal its unit, a typical scale and
its definition (``diffsim-guide signals`` prints it).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from diffsim_guide.types import SignalSpec
from eval.tasks.robomimic import layout_entries, layout_slices
from eval.tasks.robomimic import state_from_obs as layout_vector
from eval.tasks.signal_ops import DT_S, box_signed_distance, norm, object_and_hand

# (key, size) in the order they are concatenated into the state vector. The first four are
# robomimic's low-dim Can observation; quaternions are (x, y, z, w) as robosuite gives them.
STATE_LAYOUT: tuple[tuple[str, int], ...] = (
    ("object", 14),  # can pos (3), can quat (4), can-to-eef pos (3), can-to-eef quat (4)
    ("robot0_eef_pos", 3),
    ("robot0_eef_quat", 4),
    ("robot0_gripper_qpos", 2),
    ("robot0_joint_pos", 7),
    ("robot0_joint_vel", 7),
)
STATE_DIM = sum(n for _, n in STATE_LAYOUT)


SLICES = layout_slices(STATE_LAYOUT)
# The entries the learned world model predicts: can pose, eef position, gripper, joint state.
# The relative can-to-eef pose and the eef quaternion (whose sign flips between equivalent
# values) are derived quantities that no signal reads; the model holds them at their start.
WM_MODELED = layout_entries(STATE_LAYOUT, (("object", slice(0, 7)), ("robot0_eef_pos", None), ("robot0_gripper_qpos", None),
                                           ("robot0_joint_pos", None), ("robot0_joint_vel", None)))
TABLE_Z = 0.82  # the bins' floor, the surface the can stands on
# robosuite's target region for the can (PickPlace.not_in_bin, bin 3): x in (0.1, 0.295),
# y in (0.28, 0.525), z in (0.8, 0.9); tests check these against a live environment
BIN_LOW = (0.1, 0.28, 0.8)
BIN_HIGH = (0.295, 0.525, 0.9)
BIN_CENTRE_XY = tuple((lo + hi) / 2 for lo, hi in zip(BIN_LOW[:2], BIN_HIGH[:2]))
SIGNAL_TABLE = (
    SignalSpec("can_x", "m", 0.05, "can body position in the world frame, x"),
    SignalSpec("can_y", "m", 0.05, "can body position in the world frame, y"),
    SignalSpec("can_z", "m", 0.05, "can body position in the world frame, z (the table top is at 0.82)"),
    SignalSpec("can_rzz", "1", 1.0 - math.cos(math.radians(5.0)),
               "R_zz of the can's rotation = 1 - 2 (qx^2 + qy^2) = cos(tilt); scale: 1 - cos(5 deg)"),
    SignalSpec("can_tilt_deg", "deg", 5.0, "angle between the can's axis and the world z axis"),
    SignalSpec("eef_x", "m", 0.05, "end-effector (grip site) position, x"),
    SignalSpec("eef_y", "m", 0.05, "end-effector (grip site) position, y"),
    SignalSpec("eef_z", "m", 0.05, "end-effector (grip site) position, z"),
    SignalSpec("gripper_width", "m", 0.01, "distance between the two finger joints, qpos[0] - qpos[1]"),
    SignalSpec("can_eef_dist", "m", 0.05, "distance between the can and the end effector"),
    SignalSpec("can_height", "m", 0.05, f"can_z above the bins' floor ({TABLE_Z} m); about 0.04 at rest"),
    SignalSpec("eef_height", "m", 0.05, f"eef_z above the bins' floor ({TABLE_Z} m)"),
    SignalSpec("can_bin_dist", "m", 0.05, "signed distance from the can's centre to robosuite's target region "
               "for the can (a box over the target bin; negative inside, where success is counted)"),
    SignalSpec("can_bin_xy_dist", "m", 0.05, "horizontal distance from the can's centre to the centre of "
               "robosuite's target region (the task's progress: diffsim-guide signals)"),
    SignalSpec("eef_speed", "m/s", 0.2, f"end-effector speed, |eef_pos(t) - eef_pos(t-1)| / {DT_S} s"),
    SignalSpec("can_speed", "m/s", 0.2, f"can speed, |can_pos(t) - can_pos(t-1)| / {DT_S} s"),
)
SIGNALS = tuple(s.name for s in SIGNAL_TABLE)


def can_signals(state, prev=None) -> dict:
    """state: a trace [..., T, STATE_DIM] (numpy or torch) -> {name: [..., T]}; ``prev``
    [..., STATE_DIM] is the state just before the trace (the speeds' first step; None: 0).
    A single state [STATE_DIM] is a trace of one step."""
    if state.shape[-1] != STATE_DIM:
        raise ValueError(f"state has {state.shape[-1]} entries, the Can layout has {STATE_DIM}")
    if state.ndim == 1:
        return {k: v[0] for k, v in can_signals(state[None], prev).items()}
    sig = object_and_hand(state, prev, SLICES, "can", TABLE_Z)
    xy = state[..., SLICES["object"]][..., 0:2]
    centre = xy.new_tensor(BIN_CENTRE_XY) if isinstance(xy, torch.Tensor) else np.asarray(BIN_CENTRE_XY)
    sig["can_bin_dist"] = box_signed_distance(state[..., SLICES["object"]][..., 0:3], BIN_LOW, BIN_HIGH)
    sig["can_bin_xy_dist"] = norm(torch if isinstance(xy, torch.Tensor) else np, xy - centre)
    return {k: sig[k] for k in SIGNALS}  # the signal table's order


def state_from_obs(obs: dict) -> np.ndarray:
    """Concatenate a robosuite/robomimic observation dict into the state vector."""
    return layout_vector(obs, STATE_LAYOUT)
