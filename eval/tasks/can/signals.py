"""The Can task's state layout, signal table and signal function.

Every dynamics backend (learned model, MuJoCo C, MuJoCo Warp) returns states in the layout
``STATE_LAYOUT`` below and passes them through ``can_signals``, so the STL module sees the
same dictionary from each of them. Works on numpy arrays and torch tensors of shape [..., D],
differentiably for torch. ``SIGNAL_TABLE`` gives each signal its unit, a typical scale and
its definition (``diffsim-guide signals`` prints it).
"""

from __future__ import annotations

import numpy as np
import torch

from diffsim_guide.types import SignalSpec
from eval.tasks.robomimic import layout_slices, low_dim_layout, world_model_entries
from eval.tasks.robomimic import state_from_obs as layout_vector
from eval.tasks.signal_ops import box_signed_distance, norm, object_and_hand, object_and_hand_specs, trace_signals

# robomimic's low-dim Can observation (``object``: can pos (3), quat (4), can-to-eef pos (3) and
# quat (4)) and the arm's joint state
STATE_LAYOUT = low_dim_layout(14)
STATE_DIM = sum(n for _, n in STATE_LAYOUT)
SLICES = layout_slices(STATE_LAYOUT)
WM_MODELED = world_model_entries(STATE_LAYOUT)
TABLE_Z = 0.82  # the bins' floor, the surface the can stands on
# robosuite's target region for the can (PickPlace.not_in_bin, bin 3): x in (0.1, 0.295),
# y in (0.28, 0.525), z in (0.8, 0.9); tests check these against a live environment
BIN_LOW = (0.1, 0.28, 0.8)
BIN_HIGH = (0.295, 0.525, 0.9)
BIN_CENTRE_XY = tuple((lo + hi) / 2 for lo, hi in zip(BIN_LOW[:2], BIN_HIGH[:2]))
_SHARED = object_and_hand_specs("can", TABLE_Z, "the bins' floor", "about 0.04 at rest")
SIGNAL_TABLE = (
    *(_SHARED[k] for k in ("can_x", "can_y", "can_z", "can_rzz", "can_tilt_deg", "eef_x", "eef_y", "eef_z",
                           "gripper_width", "can_eef_dist", "can_height", "eef_height")),
    SignalSpec("can_bin_dist", "m", 0.05, "signed distance from the can's centre to robosuite's target region "
               "for the can (a box over the target bin; negative inside, where success is counted)"),
    SignalSpec("can_bin_xy_dist", "m", 0.05, "horizontal distance from the can's centre to the centre of "
               "robosuite's target region (the task's progress: diffsim-guide signals)"),
    _SHARED["eef_speed"],
    _SHARED["can_speed"],
)
SIGNALS = tuple(s.name for s in SIGNAL_TABLE)


def can_signals(state, prev=None) -> dict:
    """state: a trace [..., T, STATE_DIM] (numpy or torch) -> {name: [..., T]}; ``prev``
    [..., STATE_DIM] is the state just before the trace (the speeds' first step; None: 0).
    A single state [STATE_DIM] is a trace of one step."""
    return trace_signals(state, prev, STATE_DIM, "Can", _trace_signals)


def _trace_signals(state, prev) -> dict:
    sig = object_and_hand(state, prev, SLICES, "can", TABLE_Z)
    xy = state[..., SLICES["object"]][..., 0:2]
    centre = xy.new_tensor(BIN_CENTRE_XY) if isinstance(xy, torch.Tensor) else np.asarray(BIN_CENTRE_XY)
    sig["can_bin_dist"] = box_signed_distance(state[..., SLICES["object"]][..., 0:3], BIN_LOW, BIN_HIGH)
    sig["can_bin_xy_dist"] = norm(torch if isinstance(xy, torch.Tensor) else np, xy - centre)
    return {k: sig[k] for k in SIGNALS}  # the signal table's order


def state_from_obs(obs: dict) -> np.ndarray:
    """Concatenate a robosuite/robomimic observation dict into the state vector."""
    return layout_vector(obs, STATE_LAYOUT)
