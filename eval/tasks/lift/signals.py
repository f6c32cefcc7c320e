"""The Lift task's state layout, signal table and signal function.

The state vector is robomimic's low-dim Lift observation (``object``: the cube's position and
quaternion and the cube-to-gripper offset; the end effector's position and quaternion; the
finger joints) followed by the arm's joint positions and velocities. ``lift_signals`` maps a
trace of them (numpy or torch, differentiably) to named signals with units.
"""

from __future__ import annotations

import numpy as np

from eval.tasks.robomimic import layout_slices, low_dim_layout, world_model_entries
from eval.tasks.robomimic import state_from_obs as layout_vector
from eval.tasks.signal_ops import object_and_hand, object_and_hand_specs, trace_signals

STATE_LAYOUT = low_dim_layout(10)  # object: cube pos (3), cube quat (4, x y z w), cube - eef pos (3)
STATE_DIM = sum(n for _, n in STATE_LAYOUT)
SLICES = layout_slices(STATE_LAYOUT)
WM_MODELED = world_model_entries(STATE_LAYOUT)
TABLE_Z = 0.8  # the table top (robosuite's table_offset); the cube's centre rests about 0.021 above it
_SHARED = object_and_hand_specs("cube", TABLE_Z, "the table top", "about 0.021 at rest, success above 0.04")
SIGNAL_TABLE = tuple(_SHARED[k] for k in ("cube_x", "cube_y", "cube_z", "cube_height", "cube_rzz", "cube_tilt_deg",
                                           "eef_x", "eef_y", "eef_z", "eef_height", "gripper_width", "cube_eef_dist",
                                           "eef_speed", "cube_speed"))
SIGNALS = tuple(s.name for s in SIGNAL_TABLE)


def lift_signals(state, prev=None) -> dict:
    """state: a trace [..., T, STATE_DIM] (numpy or torch) -> {name: [..., T]}; ``prev``
    [..., STATE_DIM] is the state just before the trace (the speeds' first step; None: 0).
    A single state [STATE_DIM] is a trace of one step."""
    return trace_signals(state, prev, STATE_DIM, "Lift", lambda trace, p: object_and_hand(trace, p, SLICES, "cube", TABLE_Z))


def state_from_obs(obs: dict) -> np.ndarray:
    """Concatenate a robosuite/robomimic observation dict into the state vector."""
    return layout_vector(obs, STATE_LAYOUT)
