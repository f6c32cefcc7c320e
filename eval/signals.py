"""The one shared function from a low-dim state vector to named signals.

Every dynamics backend (learned model, MuJoCo C, MuJoCo Warp) returns states in the layout
``STATE_LAYOUT`` below and passes them through ``can_signals``, so the STL module sees the
same dictionary from each of them. Works on numpy arrays and torch tensors of shape [..., D],
differentiably for torch.

Signals (units in the name where they matter):

| name            | definition                                                         |
|-----------------|--------------------------------------------------------------------|
| can_x/y/z       | can body position in the world frame, m                             |
| can_rzz         | R_zz of the can's rotation = 1 - 2 (qx^2 + qy^2) = cos(tilt)        |
| can_tilt_deg    | angle between the can's axis and the world z axis, degrees         |
| eef_x/y/z       | end-effector (grip site) position, m                                |
| gripper_width   | distance between the two finger joints, qpos[0] - qpos[1], m        |
| can_eef_dist    | distance between can and end effector, m                            |
"""

from __future__ import annotations

import math

import numpy as np
import torch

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


def _offsets() -> dict[str, slice]:
    out, i = {}, 0
    for key, n in STATE_LAYOUT:
        out[key] = slice(i, i + n)
        i += n
    return out


SLICES = _offsets()
# The entries the learned world model predicts: can pose, eef position, gripper, joint state.
# The relative can-to-eef pose and the eef quaternion (whose sign flips between equivalent
# values) are derived quantities that no signal reads; the model holds them at their start.
WM_MODELED = tuple(
    i
    for key, part in (("object", slice(0, 7)), ("robot0_eef_pos", None), ("robot0_gripper_qpos", None),
                      ("robot0_joint_pos", None), ("robot0_joint_vel", None))
    for i in range(STATE_DIM)[SLICES[key]][part or slice(None)]
)
SIGNALS = (
    "can_x", "can_y", "can_z", "can_rzz", "can_tilt_deg",
    "eef_x", "eef_y", "eef_z", "gripper_width", "can_eef_dist",
)


def tilt_deg_from_quat(q):
    """Tilt of a body's z axis from the world's, degrees, from quaternions [..., 4] (x,y,z,w).

    2 * atan2(|(qx, qy)|, |(qz, qw)|): exact for any unit quaternion, and its gradient stays
    finite at zero tilt (unlike acos(R_zz)).
    """
    lib = torch if isinstance(q, torch.Tensor) else np
    s = lib.sqrt(q[..., 0] ** 2 + q[..., 1] ** 2 + 1e-16)
    c = lib.sqrt(q[..., 2] ** 2 + q[..., 3] ** 2)
    return 2.0 * lib.arctan2(s, c) * (180.0 / math.pi)


def can_signals(state) -> dict:
    """state: [..., STATE_DIM] (numpy or torch) -> {name: [...]}."""
    if state.shape[-1] != STATE_DIM:
        raise ValueError(f"state has {state.shape[-1]} entries, the Can layout has {STATE_DIM}")
    lib = torch if isinstance(state, torch.Tensor) else np
    obj = state[..., SLICES["object"]]
    can_pos, can_q = obj[..., 0:3], obj[..., 3:7]
    eef = state[..., SLICES["robot0_eef_pos"]]
    grip = state[..., SLICES["robot0_gripper_qpos"]]
    qn2 = lib.sum(can_q**2, -1)
    d = can_pos - eef
    return {
        "can_x": can_pos[..., 0],
        "can_y": can_pos[..., 1],
        "can_z": can_pos[..., 2],
        "can_rzz": 1.0 - 2.0 * (can_q[..., 0] ** 2 + can_q[..., 1] ** 2) / qn2,
        "can_tilt_deg": tilt_deg_from_quat(can_q),
        "eef_x": eef[..., 0],
        "eef_y": eef[..., 1],
        "eef_z": eef[..., 2],
        "gripper_width": grip[..., 0] - grip[..., 1],
        "can_eef_dist": lib.sqrt(lib.sum(d**2, -1) + 1e-12),
    }


def state_from_obs(obs: dict) -> np.ndarray:
    """Concatenate a robosuite/robomimic observation dict into the state vector."""
    parts = []
    for key, n in STATE_LAYOUT:
        v = np.asarray(obs[key], dtype=np.float64)
        if v.shape[-1] != n:
            raise ValueError(f"observation {key!r} has {v.shape[-1]} entries, expected {n}")
        parts.append(v)
    return np.concatenate(parts, -1)
