"""Signal arithmetic the tasks share, on numpy arrays and (differentiably) torch tensors:
tilt from a quaternion, speeds over a trace, a signed distance to a box, the angle between two
rotations. A task's signal function composes these over its own state layout."""

from __future__ import annotations

import math

import numpy as np
import torch

from diffsim_guide.types import SignalSpec

DT_S = 0.05  # one control step at 20 Hz, robosuite's control frequency here


def tilt_deg_from_quat(q):
    """Tilt of a body's z axis from the world's, degrees, from quaternions [..., 4] (x,y,z,w).

    2 * atan2(|(qx, qy)|, |(qz, qw)|): exact for any unit quaternion, and its gradient stays
    finite at zero tilt (unlike acos(R_zz)).
    """
    lib = torch if isinstance(q, torch.Tensor) else np
    s = lib.sqrt(q[..., 0] ** 2 + q[..., 1] ** 2 + 1e-16)
    c = lib.sqrt(q[..., 2] ** 2 + q[..., 3] ** 2)
    return 2.0 * lib.arctan2(s, c) * (180.0 / math.pi)


def norm(lib, v, eps: float = 1e-12):
    return lib.sqrt(lib.sum(v**2, -1) + eps)  # eps: a finite gradient at zero


def box_signed_distance(p, low, high):
    """Signed distance [...] from points p [..., 3] to the box [low, high] (negative inside)."""
    lib = torch if isinstance(p, torch.Tensor) else np
    c = (np.asarray(low) + np.asarray(high)) / 2
    h = (np.asarray(high) - np.asarray(low)) / 2
    if lib is torch:
        c, h = torch.as_tensor(c, dtype=p.dtype), torch.as_tensor(h, dtype=p.dtype)
    q = lib.abs(p - c) - h
    outside = norm(lib, lib.clip(q, 0.0, None), 1e-16)
    m = q.max(-1)
    inside = lib.clip(m.values if lib is torch else m, None, 0.0)
    return outside + inside


def speed(pos, prev_pos=None, dt: float = DT_S):
    """|pos(t) - pos(t-1)| / dt over a trace pos [..., T, k]; the first step's previous
    position is ``prev_pos`` [..., k] (None: the first step's speed is 0)."""
    lib = torch if isinstance(pos, torch.Tensor) else np
    if prev_pos is None:
        prev = pos[..., :1, :]
    else:
        prev = prev_pos[..., None, :]
        prev = prev.expand(*pos.shape[:-2], 1, pos.shape[-1]) if lib is torch else np.broadcast_to(
            prev, (*pos.shape[:-2], 1, pos.shape[-1]))
    before = lib.concatenate([prev, pos[..., :-1, :]], -2) if lib is np else torch.cat([prev, pos[..., :-1, :]], -2)
    return norm(lib, pos - before) / dt


def trace_signals(state, prev, state_dim: int, task: str, signals_of) -> dict:
    """A task's signal function around ``signals_of(trace, prev)``: ``state`` a trace [..., T,
    state_dim] (numpy or torch) or one state [state_dim] (a trace of one step), checked against
    the ``task``'s layout; ``prev`` [..., state_dim] the state just before the trace (the
    speeds' first step; None: 0)."""
    if state.shape[-1] != state_dim:
        raise ValueError(f"state has {state.shape[-1]} entries, the {task} layout has {state_dim}")
    if state.ndim == 1:
        return {k: v[0] for k, v in signals_of(state[None], prev).items()}
    return signals_of(state, prev)


def object_and_hand(state, prev, slices: dict, name: str, table_z: float) -> dict:
    """The signals every robosuite task here shares, from robomimic's low-dim layout (``slices``:
    the state layout's; the object's position and quaternion first in its ``object`` entry):
    the object's position, height above ``table_z``, R_zz, tilt and speed, named ``<name>_...``;
    the end effector's position, height and speed; the gripper's width; the object-to-hand
    distance. ``state`` [..., T, D] (numpy or torch), ``prev`` [..., D] or None (the speeds)."""
    lib = torch if isinstance(state, torch.Tensor) else np
    obj = state[..., slices["object"]]
    pos, q = obj[..., 0:3], obj[..., 3:7]
    eef = state[..., slices["robot0_eef_pos"]]
    grip = state[..., slices["robot0_gripper_qpos"]]
    return {
        f"{name}_x": pos[..., 0],
        f"{name}_y": pos[..., 1],
        f"{name}_z": pos[..., 2],
        f"{name}_height": pos[..., 2] - table_z,
        f"{name}_rzz": 1.0 - 2.0 * (q[..., 0] ** 2 + q[..., 1] ** 2) / lib.sum(q**2, -1),
        f"{name}_tilt_deg": tilt_deg_from_quat(q),
        "eef_x": eef[..., 0],
        "eef_y": eef[..., 1],
        "eef_z": eef[..., 2],
        "eef_height": eef[..., 2] - table_z,
        "gripper_width": grip[..., 0] - grip[..., 1],
        f"{name}_eef_dist": norm(lib, pos - eef),
        "eef_speed": speed(eef, None if prev is None else prev[..., slices["robot0_eef_pos"]]),
        f"{name}_speed": speed(pos, None if prev is None else prev[..., slices["object"]][..., 0:3]),
    }


def object_and_hand_specs(name: str, table_z: float, surface: str, height_note: str) -> dict[str, SignalSpec]:
    """The signal table's rows of ``object_and_hand``'s signals, by name (a task orders them and
    adds its own): ``name`` the object, ``surface`` what ``table_z`` is (the heights' zero),
    ``height_note`` the object's height at rest (and at success)."""
    specs = (
        SignalSpec(f"{name}_x", "m", 0.05, f"{name} body position in the world frame, x"),
        SignalSpec(f"{name}_y", "m", 0.05, f"{name} body position in the world frame, y"),
        SignalSpec(f"{name}_z", "m", 0.05, f"{name} body position in the world frame, z ({surface} is at {table_z})"),
        SignalSpec(f"{name}_height", "m", 0.05, f"{name}_z above {surface} ({table_z} m); {height_note}"),
        SignalSpec(f"{name}_rzz", "1", 1.0 - math.cos(math.radians(5.0)),
                   f"R_zz of the {name}'s rotation = 1 - 2 (qx^2 + qy^2) = cos(tilt); scale: 1 - cos(5 deg)"),
        SignalSpec(f"{name}_tilt_deg", "deg", 5.0, f"angle between the {name}'s axis and the world z axis"),
        SignalSpec("eef_x", "m", 0.05, "end-effector (grip site) position, x"),
        SignalSpec("eef_y", "m", 0.05, "end-effector (grip site) position, y"),
        SignalSpec("eef_z", "m", 0.05, "end-effector (grip site) position, z"),
        SignalSpec("eef_height", "m", 0.05, f"eef_z above {surface} ({table_z} m)"),
        SignalSpec("gripper_width", "m", 0.01, "distance between the two finger joints, qpos[0] - qpos[1]"),
        SignalSpec(f"{name}_eef_dist", "m", 0.05, f"distance between the {name} and the end effector"),
        SignalSpec("eef_speed", "m/s", 0.2, f"end-effector speed, |eef_pos(t) - eef_pos(t-1)| / {DT_S} s"),
        SignalSpec(f"{name}_speed", "m/s", 0.2, f"{name} speed, |{name}_pos(t) - {name}_pos(t-1)| / {DT_S} s"),
    )
    return {s.name: s for s in specs}


def hand_way(dist, width, open_width: float, held_width: float, near: float, grasp: float):
    """The way left to a grasp, in metres: the hand's distance to the object plus ``grasp`` for
    closing on it, of which the hand's closing share (``width`` from ``open_width`` down to
    ``held_width``) counts only within ``near`` of the object. Numpy or torch, [...]."""
    lib = torch if isinstance(dist, torch.Tensor) else np
    closing = lib.clip((width - held_width) / (open_width - held_width), 0.0, 1.0)
    return dist + grasp * lib.where(dist < near, closing, lib.ones_like(closing))


def angle_between(q1, q2):
    """Rotation angle (rad) of q1^-1 q2 for (x, y, z, w) quaternions [..., 4], accurate near 0."""
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    q2 = q2 / np.linalg.norm(q2, axis=-1, keepdims=True)
    v1, w1, v2, w2 = -q1[..., :3], q1[..., 3:], q2[..., :3], q2[..., 3:]  # conj(q1) * q2
    v = w1 * v2 + w2 * v1 + np.cross(v1, v2)
    w = (w1 * w2)[..., 0] - np.sum(v1 * v2, -1)
    return 2 * np.arctan2(np.linalg.norm(v, axis=-1), np.abs(w))
