"""The controllers of ``controller.py`` for one world, compiled with numba, and the substep loop.

``controller.py`` states robosuite's OSC_POSE and gripper controllers over a batch of worlds in
numpy: the reference, clear to read and tested against robosuite. For one world, numpy's
per-call overhead on 7x7 matrices costs more than MuJoCo's physics step. These are the same
formulas over one world's arrays, compiled (``nogil``), and the whole action step of a world
(``mj_step1``, the controller, ``mj_step2`` for every substep) as one compiled function that
calls MuJoCo's C library itself, so that a thread runs it without the GIL while other
threads run other worlds. ``tests/eval/tasks/can/test_sim_engine.py`` checks them against the numpy
reference.
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
import numba
import numpy as np

from diffsim_guide.sim.controller import ControllerParams

_jit = numba.njit(cache=True, nogil=True, fastmath=False)


@_jit
def osc_goal_one(ref_pos, ref_ori, d_pos, rot, origin_pos, origin_ori):
    """Goal position [3] and orientation [3, 3] in the world frame, as ``controller.goal_from_deltas``,
    from the action's ``controller.goal_deltas`` (computed for the whole chunk beforehand)."""
    goal_pos_base = (ref_pos - origin_pos) @ origin_ori + d_pos
    cur_base = origin_ori.T @ ref_ori
    goal_ori_base = rot @ cur_base
    return origin_pos + goal_pos_base @ origin_ori.T, origin_ori @ goal_ori_base


@_jit
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@_jit
def _spd_inverse(A):
    """Inverse of a symmetric positive definite matrix through its Cholesky factor.

    robosuite inverts the arm's mass matrix with ``inv`` and the operational-space matrices
    with ``pinv`` (an SVD). For these full-rank matrices all three agree to rounding, and this
    costs a fifth of one SVD. A matrix that is not positive definite (a singular Jacobian) goes
    to ``pinv``, as in robosuite."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 1e-12 * abs(A[j, j]):
            return np.linalg.pinv(A)
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    Li = np.zeros((n, n))  # L^-1, lower triangular
    for i in range(n):
        Li[i, i] = 1.0 / L[i, i]
        for j in range(i):
            v = 0.0
            for k in range(j, i):
                v -= L[i, k] * Li[k, j]
            Li[i, j] = v / L[i, i]
    out = np.empty((n, n))  # A^-1 = L^-T L^-1
    for i in range(n):
        for j in range(i, n):
            v = 0.0
            for k in range(j, n):
                v += Li[k, i] * Li[k, j]
            out[i, j] = v
            out[j, i] = v
    return out


@_jit
def osc_torque_one(goal_pos, goal_ori, ref_pos, ref_ori, jacp, jacr, qvel, M_full, qfrc_bias, qpos,
                   qpos_idx, qvel_idx, kp, kd, initial_joint, nullspace_kp, uncoupling):
    """Arm torques [7] (before clipping), as ``controller.osc_torques`` for one world.

    jacp, jacr [3, nv]: the site Jacobian; M_full [nv, nv]; the rest are MjData's arrays. The
    products are written out as loops over these small matrices (a BLAS call costs more than
    its arithmetic here) and the inverses go through ``_spd_inverse``."""
    n = len(qvel_idx)
    nv = len(qvel)
    J = np.empty((6, n))
    M = np.empty((n, n))
    for j in range(n):
        for i in range(3):
            J[i, j] = jacp[i, qvel_idx[j]]
            J[3 + i, j] = jacr[i, qvel_idx[j]]
        for i in range(n):
            M[i, j] = M_full[qvel_idx[i], qvel_idx[j]]
    force = np.empty(3)
    torque = np.empty(3)
    for i in range(3):
        vel = 0.0
        wvel = 0.0
        for k in range(nv):  # the end effector's velocity: the full Jacobian times the full qvel
            vel += jacp[i, k] * qvel[k]
            wvel += jacr[i, k] * qvel[k]
        force[i] = (goal_pos[i] - ref_pos[i]) * kp[i] - vel * kd[i]
        torque[i] = -wvel * kd[3 + i]
    err = 0.5 * (_cross(ref_ori[:, 0], goal_ori[:, 0]) + _cross(ref_ori[:, 1], goal_ori[:, 1])
                 + _cross(ref_ori[:, 2], goal_ori[:, 2]))
    for i in range(3):
        torque[i] += err[i] * kp[3 + i]
    Minv = _spd_inverse(M)
    JMinv = np.zeros((6, n))
    for i in range(6):
        for j in range(n):
            v = 0.0
            for k in range(n):
                v += J[i, k] * Minv[k, j]
            JMinv[i, j] = v
    lam_inv = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            v = 0.0
            for k in range(n):
                v += JMinv[i, k] * J[j, k]
            lam_inv[i, j] = v
    lam_full = _spd_inverse(lam_inv)
    wrench = np.empty(6)
    if uncoupling:  # the position and orientation blocks of lam_inv are Jp Minv Jp^T and Jr Minv Jr^T
        lam_pos = _spd_inverse(lam_inv[:3, :3].copy())
        lam_ori = _spd_inverse(lam_inv[3:, 3:].copy())
        for i in range(3):
            wrench[i] = lam_pos[i, 0] * force[0] + lam_pos[i, 1] * force[1] + lam_pos[i, 2] * force[2]
            wrench[3 + i] = lam_ori[i, 0] * torque[0] + lam_ori[i, 1] * torque[1] + lam_ori[i, 2] * torque[2]
    else:
        ft = np.empty(6)
        ft[:3] = force
        ft[3:] = torque
        for i in range(6):
            v = 0.0
            for k in range(6):
                v += lam_full[i, k] * ft[k]
            wrench[i] = v
    kv = np.sqrt(nullspace_kp) * 2.0
    pose_err = np.empty(n)
    for j in range(n):
        pose_err[j] = nullspace_kp * (initial_joint[j] - qpos[qpos_idx[j]]) - kv * qvel[qvel_idx[j]]
    pose = np.zeros(n)
    for i in range(n):
        for k in range(n):
            pose[i] += M[i, k] * pose_err[k]
    # Jbar = Minv J^T lam_full = (J Minv)^T lam_full; tau = J^T wrench + bias + (I - Jbar J)^T pose
    Jbar = np.zeros((n, 6))
    for i in range(n):
        for j in range(6):
            v = 0.0
            for k in range(6):
                v += JMinv[k, i] * lam_full[k, j]
            Jbar[i, j] = v
    tau = np.empty(n)
    for i in range(n):
        v = qfrc_bias[qvel_idx[i]] + pose[i]
        for k in range(6):
            v += J[k, i] * wrench[k]
        # (null^T pose)_i = pose_i - sum_r (Jbar J)[r, i] pose_r, (Jbar J)[r, i] = sum_k Jbar[r, k] J[k, i]
        for r in range(n):
            JbJ = 0.0
            for k in range(6):
                JbJ += Jbar[r, k] * J[k, i]
            v -= JbJ * pose[r]
        tau[i] = v
    return tau


@_jit
def _clip_into(ctrl, idx, values, rng):
    for k in range(len(idx)):
        ctrl[idx[k]] = min(max(values[k], rng[k, 0]), rng[k, 1])


def _load_libmujoco():
    """MuJoCo's C functions that the substep loop calls, from the library the ``mujoco`` package
    itself loaded (pointers as integers); None where that library cannot be found."""
    here = os.path.dirname(mujoco.__file__)
    paths = sorted(glob.glob(os.path.join(here, "libmujoco*")) + glob.glob(os.path.join(here, "mujoco*.dll")))
    if not paths:
        return None
    try:
        lib = ctypes.CDLL(paths[0])
    except OSError:
        return None
    ptr = ctypes.c_size_t
    fns = {}
    for name, args in (("mj_step1", [ptr, ptr]), ("mj_step2", [ptr, ptr]), ("mj_jacSite", [ptr, ptr, ptr, ptr, ctypes.c_int]),
                       ("mj_fullM", [ptr, ptr, ptr])):
        f = getattr(lib, name)  # a compiled symbol by name
        f.argtypes, f.restype = args, None
        fns[name] = f
    return fns


_LIB = _load_libmujoco()
if _LIB is not None:
    _mj_step1, _mj_step2, _mj_jacSite, _mj_fullM = (_LIB[k] for k in ("mj_step1", "mj_step2", "mj_jacSite", "mj_fullM"))

    # not cached: the C functions' addresses are compiled in, and differ from process to process;
    # the compile takes about 10 s at the first action step of each process
    @numba.njit(nogil=True)
    def _native_action_step(m_ptr, d_ptr, substeps, site, site_xpos, site_xmat, qpos, qvel, qM, qfrc_bias, ctrl,
                            jacp, jacr, M, d_pos, rot, grip_ctrl, origin_pos, origin_ori,
                            qpos_idx, qvel_idx, kp, kd, initial_joint, nullspace_kp, uncoupling, arm_idx, arm_rng,
                            grip_idx, grip_rng):
        """``CompiledController.action_step``'s loop with MuJoCo called from compiled code: no
        Python and no GIL between substeps. MjData's arrays are views of its memory."""
        goal_pos = np.zeros(3)
        goal_ori = np.eye(3)
        for s in range(substeps):
            _mj_step1(m_ptr, d_ptr)
            ref_pos = site_xpos[site].copy()
            ref_ori = site_xmat[site].copy().reshape((3, 3))
            if s == 0:
                goal_pos, goal_ori = osc_goal_one(ref_pos, ref_ori, d_pos, rot, origin_pos, origin_ori)
            _mj_jacSite(m_ptr, d_ptr, jacp.ctypes.data, jacr.ctypes.data, site)
            _mj_fullM(m_ptr, M.ctypes.data, qM.ctypes.data)
            tau = osc_torque_one(goal_pos, goal_ori, ref_pos, ref_ori, jacp, jacr, qvel, M, qfrc_bias, qpos,
                                 qpos_idx, qvel_idx, kp, kd, initial_joint, nullspace_kp, uncoupling)
            _clip_into(ctrl, arm_idx, tau, arm_rng)
            _clip_into(ctrl, grip_idx, grip_ctrl, grip_rng)
            _mj_step2(m_ptr, d_ptr)

    @numba.njit(nogil=True)
    def _native_chunk(m_ptr, d_ptr, t_first, substeps, site, site_xpos, site_xmat, qpos, qvel, qM, qfrc_bias, ctrl,
                      jacp, jacr, M, d_pos, rot, grip_ctrls, qpos_out, qvel_out, origin_pos, origin_ori, qpos_idx,
                      qvel_idx, kp, kd, initial_joint, nullspace_kp, uncoupling, arm_idx, arm_rng, grip_idx, grip_rng):
        """Actions t_first..H-1 of one world, one ``_native_action_step`` each, recording qpos and
        qvel after each: a whole chunk per call, so no Python runs between its actions."""
        for t in range(t_first, d_pos.shape[0]):
            _native_action_step(m_ptr, d_ptr, substeps, site, site_xpos, site_xmat, qpos, qvel, qM, qfrc_bias, ctrl,
                                jacp, jacr, M, d_pos[t], rot[t], grip_ctrls[t], origin_pos, origin_ori, qpos_idx,
                                qvel_idx, kp, kd, initial_joint, nullspace_kp, uncoupling, arm_idx, arm_rng, grip_idx,
                                grip_rng)
            qpos_out[t] = qpos
            qvel_out[t] = qvel


class CompiledController:
    """One world's action step: ``substeps`` x (``mj_step1``, OSC torques, ``mj_step2``)."""

    def __init__(self, m: mujoco.MjModel, p: ControllerParams, native: bool | None = None):
        """``native``: run the substep loop in compiled code that calls libmujoco directly
        (None: wherever the library is found). It gives bit-identical states to the Python
        loop, and it holds no GIL, so the engine's threads step worlds in parallel
        (``benchmarks/sim_rollout.py``: 2.3x the world-steps per second on 2 threads)."""
        if native and _LIB is None:
            raise RuntimeError("the native substep loop needs the mujoco package's libmujoco, which was not found")
        self.native = _LIB is not None if native is None else native
        self.m, self.p = m, p
        f = lambda a: np.ascontiguousarray(a, np.float64)  # noqa: E731
        i = lambda a: np.ascontiguousarray(a, np.int64)  # noqa: E731
        self.goal_args = (f(p.origin_pos), f(p.origin_ori))
        self.torque_args = (i(p.qpos_idx), i(p.qvel_idx), f(p.kp), f(p.kd), f(p.initial_joint), float(p.nullspace_kp),
                            bool(p.uncoupling))
        self.arm = (i(p.arm_actuators), f(p.arm_ctrl_range))
        self.grip = (i(p.grip_actuators), f(p.grip_ctrl_range))

    def scratch(self):
        """Per-thread buffers for the Jacobian and the mass matrix."""
        nv = self.m.nv
        return np.zeros((3, nv)), np.zeros((3, nv)), np.zeros((nv, nv))

    def chunk(self, d: mujoco.MjData, d_pos: np.ndarray, rot: np.ndarray, grip_ctrls: np.ndarray, t_first: int,
              substeps: int, buf):
        """Advance world ``d`` through actions ``t_first``..H-1 in one native call -> (qpos [H, nq],
        qvel [H, nv]) after each action (rows before ``t_first`` are left NaN). d_pos [H, 3] and
        rot [H, 3, 3]: the arm actions' ``controller.goal_deltas``; grip_ctrls [H, 2]. Only with
        the native loop; the same states as ``action_step`` called for each action."""
        if not self.native:
            raise RuntimeError("chunk needs the native substep loop")
        m, site = self.m, self.p.eef_site
        jacp, jacr, M = buf
        H = len(d_pos)
        qpos_out = np.full((H, m.nq), np.nan)
        qvel_out = np.full((H, m.nv), np.nan)
        f = lambda a: np.ascontiguousarray(a, np.float64)  # noqa: E731
        _native_chunk(m._address, d._address, t_first, substeps, site, d.site_xpos, d.site_xmat, d.qpos, d.qvel, d.qM,
                      d.qfrc_bias, d.ctrl, jacp, jacr, M, f(d_pos), f(rot), f(grip_ctrls), qpos_out, qvel_out,
                      *self.goal_args, *self.torque_args, *self.arm, *self.grip)
        return qpos_out, qvel_out

    def action_step(self, d: mujoco.MjData, d_pos: np.ndarray, rot: np.ndarray, grip_ctrl: np.ndarray, substeps: int,
                    buf):
        """Advance world ``d`` by one action: d_pos [3] and rot [3, 3], the arm action's
        ``controller.goal_deltas``; grip_ctrl [2] (the gripper controller's output, clipped here
        to the actuators' range as robosuite does)."""
        m, site = self.m, self.p.eef_site
        jacp, jacr, M = buf
        f = lambda a: np.ascontiguousarray(a, np.float64)  # noqa: E731
        d_pos, rot, grip_ctrl = f(d_pos), f(rot), f(grip_ctrl)
        if self.native:
            _native_action_step(m._address, d._address, substeps, site, d.site_xpos, d.site_xmat, d.qpos, d.qvel, d.qM,
                                d.qfrc_bias, d.ctrl, jacp, jacr, M, d_pos, rot, grip_ctrl, *self.goal_args,
                                *self.torque_args, *self.arm, *self.grip)
            return
        goal_pos = goal_ori = None
        for s in range(substeps):
            mujoco.mj_step1(m, d)
            ref_pos = d.site_xpos[site]
            ref_ori = d.site_xmat[site].reshape(3, 3)
            if s == 0:
                goal_pos, goal_ori = osc_goal_one(ref_pos, ref_ori, d_pos, rot, *self.goal_args)
            mujoco.mj_jacSite(m, d, jacp, jacr, site)
            mujoco.mj_fullM(m, M, d.qM)
            tau = osc_torque_one(goal_pos, goal_ori, ref_pos, ref_ori, jacp, jacr, d.qvel, M, d.qfrc_bias, d.qpos,
                                 *self.torque_args)
            _clip_into(d.ctrl, self.arm[0], tau, self.arm[1])
            _clip_into(d.ctrl, self.grip[0], grip_ctrl, self.grip[1])
            mujoco.mj_step2(m, d)
