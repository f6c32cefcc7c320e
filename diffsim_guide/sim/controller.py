"""robosuite's OSC_POSE arm controller and its gripper controller, over a batch of worlds.

Plain functions over explicit arrays, leading axis N (worlds). They reproduce robosuite 1.5's
``OperationalSpaceController`` (delta input, base frame, "achieved" goal update, fixed
impedance, uncoupled position and orientation) and ``SimpleGripController`` with the Panda
gripper's ``format_action``, step for step, so that robosuite's Python is not in the loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ControllerParams:
    """What the controllers need from the scene (all from robosuite's live controller)."""

    qpos_idx: np.ndarray  # [7] arm joints in qpos
    qvel_idx: np.ndarray  # [7] arm joints in qvel
    arm_actuators: np.ndarray  # [7]
    arm_ctrl_range: np.ndarray  # [7, 2]
    grip_actuators: np.ndarray  # [2]
    grip_ctrl_range: np.ndarray  # [2, 2]
    eef_site: int
    origin_pos: np.ndarray  # [3] the controller's base frame
    origin_ori: np.ndarray  # [3, 3]
    kp: np.ndarray  # [6]
    kd: np.ndarray  # [6]
    output_min: np.ndarray  # [6]
    output_max: np.ndarray  # [6]
    input_min: np.ndarray  # [6]
    input_max: np.ndarray  # [6]
    initial_joint: np.ndarray  # [7] nullspace posture
    nullspace_kp: float = 10.0
    uncoupling: bool = True
    grip_speed: float = 0.2
    grip_sign: tuple = (-1.0, 1.0)  # PandaGripper.format_action


def scale_action(p: ControllerParams, a: np.ndarray, xp=np) -> np.ndarray:
    """[N, 6] in input range -> [N, 6] in output range (robosuite's Controller.scale_action).
    ``xp``: the array module of ``a`` (numpy, or ``jax.numpy`` for the mjx engine)."""
    scale = np.abs(p.output_max - p.output_min) / np.abs(p.input_max - p.input_min)
    out_t = (p.output_max + p.output_min) / 2.0
    in_t = (p.input_max + p.input_min) / 2.0
    return (xp.clip(a, p.input_min, p.input_max) - in_t) * scale + out_t


def _dot_rows(a: np.ndarray) -> np.ndarray:
    """Row-wise a . a as ``np.dot`` of each row computes it (a batched matmul rounds the same way;
    ``einsum`` and sums do not, in the last bit)."""
    return (a[:, None, :] @ a[:, :, None])[:, 0, 0]


def axisangle_to_mat(v: np.ndarray) -> np.ndarray:
    """[N, 3] axis-angle -> [N, 3, 3], as robosuite's ``quat2mat(axisangle2quat(v))`` computes it."""
    angle = np.sqrt(_dot_rows(v))  # np.linalg.norm of each row
    zero = angle == 0.0  # math.isclose(angle, 0.0): only an exact zero
    axis = v / np.where(zero, 1.0, angle)[:, None]
    q = np.zeros(v.shape[:-1] + (4,))  # x, y, z, w
    q[:, 3] = np.cos(angle / 2.0)
    q[:, :3] = axis * np.sin(angle / 2.0)[:, None]
    q[zero] = (0.0, 0.0, 0.0, 1.0)
    return quat_to_mat(q)


_EPS = np.finfo(float).eps * 4.0  # robosuite's transform_utils.EPS


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """[N, 4] (x, y, z, w) -> [N, 3, 3], robosuite's ``quat2mat`` to the bit, batched.

    robosuite's (numba-compiled) ``quat2mat`` rounds the quaternion to float32, computes its
    squared norm and the products in float32, scales it in float64 and rounds it back; the
    diagonal's ``1.0 - a - b`` then runs in float64 and the off-diagonal sums in float32. The
    rounding is not noise here: the goal orientation is off by up to 1e-8 without it, which
    the contact solver can grow to a visible deviation in 16 steps.
    """
    q = np.ascontiguousarray(np.asarray(q).astype(np.float32)[:, [3, 0, 1, 2]])  # w, x, y, z
    n = _dot_rows(q)  # float32
    small = n < _EPS
    s = np.sqrt(2.0 / np.where(small, 1.0, n).astype(np.float64))  # q *= math.sqrt(2.0 / n): in float64,
    w, x, y, z = (q * s[:, None]).astype(np.float32).T  # then stored into the float32 q
    f = np.float64
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1.0 - f(y * y) - f(z * z)
    R[:, 0, 1] = x * y - z * w
    R[:, 0, 2] = x * z + y * w
    R[:, 1, 0] = x * y + z * w
    R[:, 1, 1] = 1.0 - f(x * x) - f(z * z)
    R[:, 1, 2] = y * z - x * w
    R[:, 2, 0] = x * z - y * w
    R[:, 2, 1] = y * z + x * w
    R[:, 2, 2] = 1.0 - f(x * x) - f(y * y)
    R[small] = np.eye(3)
    return R


def goal_deltas(p: ControllerParams, arm_action: np.ndarray):
    """arm_action [N, 6] in [-1, 1] -> the goal's position delta [N, 3] in the controller's
    frame and its rotation [N, 3, 3]: what a policy step adds to the current pose. They depend
    on the action alone, so the engines compute them for a whole chunk at once."""
    d = scale_action(p, arm_action)
    return d[:, :3], axisangle_to_mat(d[:, 3:6])


def goal_from_deltas(p: ControllerParams, ref_pos, ref_ori, d_pos, rot):
    """At a policy step: the goal position and orientation in the world frame, from what the
    controller reads (ref_pos [N, 3], ref_ori [N, 3, 3]) and ``goal_deltas``' output."""
    Ro = p.origin_ori
    goal_pos_base = (ref_pos - p.origin_pos) @ Ro + d_pos  # world_to_origin_frame + delta
    cur_base = Ro.T @ ref_ori  # goal_origin_to_eef_pose
    goal_ori_base = rot @ cur_base
    return p.origin_pos + goal_pos_base @ Ro.T, Ro @ goal_ori_base


def orientation_error(desired: np.ndarray, current: np.ndarray) -> np.ndarray:
    """[N, 3, 3] x2 -> [N, 3]: 0.5 * sum_i cross(current[:, i], desired[:, i])."""
    return 0.5 * np.cross(current, desired, axis=1).sum(-1)


def osc_torques(p: ControllerParams, goal_pos, goal_ori, ref_pos, ref_ori, J_full, M, bias, q, qd, qvel_full, J_pos_full, J_ori_full):
    """Arm torques [N, 7] (before clipping to the actuators' range).

    J_full [N, 6, 7] and M [N, 7, 7] restricted to the arm; bias = qfrc_bias of the arm [N, 7];
    q, qd: arm joint positions and velocities [N, 7]; the end effector's velocity is the full
    Jacobian times the full qvel, as robosuite computes it.
    """
    pos_err = goal_pos - ref_pos
    vel = np.einsum("nij,nj->ni", J_pos_full, qvel_full)
    wvel = np.einsum("nij,nj->ni", J_ori_full, qvel_full)
    force = pos_err * p.kp[:3] - vel * p.kd[:3]
    torque = orientation_error(goal_ori, ref_ori) * p.kp[3:] - wvel * p.kd[3:]
    Minv = np.linalg.inv(M)
    Jp, Jr = J_full[:, :3], J_full[:, 3:]
    lam_full = np.linalg.pinv(J_full @ Minv @ J_full.transpose(0, 2, 1))
    if p.uncoupling:
        lam_pos = np.linalg.pinv(Jp @ Minv @ Jp.transpose(0, 2, 1))
        lam_ori = np.linalg.pinv(Jr @ Minv @ Jr.transpose(0, 2, 1))
        wrench = np.concatenate([np.einsum("nij,nj->ni", lam_pos, force), np.einsum("nij,nj->ni", lam_ori, torque)], -1)
    else:
        wrench = np.einsum("nij,nj->ni", lam_full, np.concatenate([force, torque], -1))
    tau = np.einsum("nji,nj->ni", J_full, wrench) + bias
    Jbar = Minv @ J_full.transpose(0, 2, 1) @ lam_full
    null = np.eye(7)[None] - Jbar @ J_full
    kv = np.sqrt(p.nullspace_kp) * 2
    pose = np.einsum("nij,nj->ni", M, p.nullspace_kp * (p.initial_joint - q) - kv * qd)
    return tau + np.einsum("nji,nj->ni", null, pose)


def gripper_step(p: ControllerParams, current_action, grip_action):
    """Panda's format_action then SimpleGripController: (new current_action [N, 2], ctrl [N, 2])."""
    cur = np.clip(current_action + np.array(p.grip_sign) * p.grip_speed * np.sign(grip_action)[:, None], -1.0, 1.0)
    lo, hi = p.grip_ctrl_range[:, 0], p.grip_ctrl_range[:, 1]
    # scale_action with input = output = [-1, 1] is the identity; then bias + weight * action
    return cur, 0.5 * (hi + lo) + 0.5 * (hi - lo) * cur



def gripper_commands(p: ControllerParams, start_actions, grip_actions, t0):
    """``gripper_step`` over whole chunks, which it can be since the gripper controller does not
    depend on the physics. start_actions: N of them, each world's accumulated action at its
    first step t0[i] (as a SimState holds it: 2 entries, or 1 for both fingers); grip_actions
    [N, H] -> (ctrl [N, H, 2], accumulated action after each step [N, H, 2]); rows before
    t0[i] are meaningless."""
    N, H = grip_actions.shape
    ctrl = np.empty((N, H, 2))
    after = np.empty((N, H, 2))
    cur = np.zeros((N, 2))
    for t in range(H):
        for i in np.nonzero(t0 == t)[0]:
            cur[i] = start_actions[i]
        cur, ctrl[:, t] = gripper_step(p, cur, grip_actions[:, t])
        after[:, t] = cur
    return ctrl, after
