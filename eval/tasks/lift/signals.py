"""The Lift task's state layout, signal table and signal function.

The state vector is robomimic's low-dim Lift observation (``object``: the cube's position and
quaternion and the cube-to-gripper offset; the end effector's position and quaternion; the
finger joints) followed by the arm's joint positions and velocities. ``lift_signals`` maps a
trace of them (numpy or torch, differentiably) to named signals with units.
"""

from __future__ import annotations

import math

import numpy as np

from diffsim_guide.types import SignalSpec
from eval.tasks.robomimic import layout_entries, layout_slices
from eval.tasks.robomimic import state_from_obs as layout_vector
from eval.tasks.signal_ops import DT_S, object_and_hand

STATE_LAYOUT: tuple[tuple[str, int], ...] = (
    ("object", 10),  # cube pos (3), cube quat (4, x y z w), cube - eef pos (3)
    ("robot0_eef_pos", 3),
    ("robot0_eef_quat", 4),
    ("robot0_gripper_qpos", 2),
    ("robot0_joint_pos", 7),
    ("robot0_joint_vel", 7),
)
STATE_DIM = sum(n for _, n in STATE_LAYOUT)


SLICES = layout_slices(STATE_LAYOUT)
# what a world model predicts: the cube's pose, the eef position, the fingers, the joints (the
# cube-to-eef offset and the eef quaternion are derived and no signal reads them)
WM_MODELED = layout_entries(STATE_LAYOUT, (("object", slice(0, 7)), ("robot0_eef_pos", None), ("robot0_gripper_qpos", None),
                                           ("robot0_joint_pos", None), ("robot0_joint_vel", None)))
TABLE_Z = 0.8  # the table top (robosuite's table_offset); the cube's centre rests about 0.021 above it
SIGNAL_TABLE = (
    SignalSpec("cube_x", "m", 0.05, "cube body position in the world frame, x (the table's centre is at 0)"),
    SignalSpec("cube_y", "m", 0.05, "cube body position in the world frame, y"),
    SignalSpec("cube_z", "m", 0.05, f"cube body position in the world frame, z (the table top is at {TABLE_Z})"),
    SignalSpec("cube_height", "m", 0.05, f"cube_z above the table top ({TABLE_Z} m); about 0.021 at rest, success above 0.04"),
    SignalSpec("cube_rzz", "1", 1.0 - math.cos(math.radians(5.0)),
               "R_zz of the cube's rotation = cos(tilt); scale: 1 - cos(5 deg)"),
    SignalSpec("cube_tilt_deg", "deg", 5.0, "angle between the cube's z axis and the world z axis"),
    SignalSpec("eef_x", "m", 0.05, "end-effector (grip site) position, x"),
    SignalSpec("eef_y", "m", 0.05, "end-effector (grip site) position, y"),
    SignalSpec("eef_z", "m", 0.05, "end-effector (grip site) position, z"),
    SignalSpec("eef_height", "m", 0.05, f"eef_z above the table top ({TABLE_Z} m)"),
    SignalSpec("gripper_width", "m", 0.01, "distance between the two finger joints, qpos[0] - qpos[1]"),
    SignalSpec("cube_eef_dist", "m", 0.05, "distance between the cube and the end effector"),
    SignalSpec("eef_speed", "m/s", 0.2, f"end-effector speed, |eef_pos(t) - eef_pos(t-1)| / {DT_S} s"),
    SignalSpec("cube_speed", "m/s", 0.2, f"cube speed, |cube_pos(t) - cube_pos(t-1)| / {DT_S} s"),
)
SIGNALS = tuple(s.name for s in SIGNAL_TABLE)


def lift_signals(state, prev=None) -> dict:
    """state: a trace [..., T, STATE_DIM] (numpy or torch) -> {name: [..., T]}; ``prev``
    [..., STATE_DIM] is the state just before the trace (the speeds' first step; None: 0).
    A single state [STATE_DIM] is a trace of one step."""
    if state.shape[-1] != STATE_DIM:
        raise ValueError(f"state has {state.shape[-1]} entries, the Lift layout has {STATE_DIM}")
    if state.ndim == 1:
        return {k: v[0] for k, v in lift_signals(state[None], prev).items()}
    return object_and_hand(state, prev, SLICES, "cube", TABLE_Z)


def state_from_obs(obs: dict) -> np.ndarray:
    """Concatenate a robosuite/robomimic observation dict into the state vector."""
    return layout_vector(obs, STATE_LAYOUT)
