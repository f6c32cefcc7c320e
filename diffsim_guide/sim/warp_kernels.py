"""The Warp engine's device code (``warp_engine.WarpEngine``): the OSC_POSE controller as Warp
functions and kernels, one thread per world. The site Jacobian comes from MuJoCo Warp's
``jac_dof``, the arm's block of the CSR mass matrix is inverted by a 7x7 Gauss-Jordan, then the
formulas of ``controller.osc_torques`` run in float32. Each controller kernel exists twice over
the same Warp functions: without backward code (the fast forward) and with its adjoint (the
``diff_`` kernels, recorded on a ``wp.Tape`` by ``warp_adjoint.py``).

This module is Warp's kernel language: its annotations are Warp's types, which Warp's compiler
checks, not Python's type checker (pyproject's ``[tool.mypy]`` leaves it out). ``wp`` and
``mjw`` are None where Warp or MuJoCo Warp is not installed (``IMPORT_ERROR`` says why).
"""

from __future__ import annotations

try:  # optional: the engine is built only when asked for
    import mujoco_warp as mjw
    import warp as wp
    from mujoco_warp._src.support import jac_dof
except ImportError as e:  # pragma: no cover - depends on the installation
    wp = mjw = None
    goal_kernel = osc_kernel = load_kernel = diff_goal_kernel = diff_osc_kernel = None  # the engine refuses to build
    IMPORT_ERROR: ImportError | None = e
else:
    IMPORT_ERROR = None

    mat77 = wp.types.matrix(shape=(7, 7), dtype=float)
    mat67 = wp.types.matrix(shape=(6, 7), dtype=float)
    mat66 = wp.types.matrix(shape=(6, 6), dtype=float)
    vec7 = wp.types.vector(length=7, dtype=float)
    vec6 = wp.types.vector(length=6, dtype=float)

    @wp.func
    def _inv7(A: mat77) -> mat77:
        """Gauss-Jordan without pivoting: for the symmetric positive definite matrices here."""
        B = mat77()
        X = mat77()
        for i in range(7):
            X[i, i] = 1.0
            for j in range(7):
                B[i, j] = A[i, j]
        for k in range(7):
            p = 1.0 / B[k, k]
            for j in range(7):
                B[k, j] = B[k, j] * p
                X[k, j] = X[k, j] * p
            for i in range(7):
                if i != k:
                    f = B[i, k]
                    for j in range(7):
                        B[i, j] = B[i, j] - f * B[k, j]
                        X[i, j] = X[i, j] - f * X[k, j]
        return X

    @wp.func
    def _inv6(A: mat66) -> mat66:
        """A 6x6 inverse through ``_inv7`` of [[A, 0], [0, 1]]."""
        B = mat77()
        B[6, 6] = 1.0
        for i in range(6):
            for j in range(6):
                B[i, j] = A[i, j]
        X = _inv7(B)
        out = mat66()
        for i in range(6):
            for j in range(6):
                out[i, j] = X[i, j]
        return out

    # The inverses' adjoints, d(A^-1) = -A^-1 dA A^-1: Warp's own would differentiate the
    # elimination's in-place updates of matrix entries, which it does not do correctly
    @wp.func_grad(_inv7)
    def _inv7_grad(A: mat77, adj_ret: mat77):
        X = _inv7(A)
        wp.adjoint[A] += -(wp.transpose(X) * adj_ret * wp.transpose(X))

    @wp.func_grad(_inv6)
    def _inv6_grad(A: mat66, adj_ret: mat66):
        X = _inv6(A)
        wp.adjoint[A] += -(wp.transpose(X) * adj_ret * wp.transpose(X))

    @wp.func
    def _col(R: wp.mat33, j: int) -> wp.vec3:
        return wp.vec3(R[0, j], R[1, j], R[2, j])

    @wp.kernel(enable_backward=False)
    def goal_kernel(site: int, site_xpos: wp.array2d(dtype=wp.vec3), site_xmat: wp.array2d(dtype=wp.mat33),
                     dpos: wp.array(dtype=wp.vec3), drot: wp.array(dtype=wp.mat33),
                     goal_pos: wp.array(dtype=wp.vec3), goal_ori: wp.array(dtype=wp.mat33)):
        """At an action's first substep: the goal from the pose the controller reads (world frame)."""
        w = wp.tid()
        goal_pos[w] = site_xpos[w, site] + dpos[w]
        goal_ori[w] = drot[w] * site_xmat[w, site]

    @wp.func
    def _arm_terms(body_parentid: wp.array(dtype=int), body_rootid: wp.array(dtype=int), dof_bodyid: wp.array(dtype=int),
                   body_isdofancestor: wp.array2d(dtype=int), subtree_com: wp.array2d(dtype=wp.vec3),
                   cdof: wp.array2d(dtype=wp.spatial_vector), qpos: wp.array2d(dtype=float), qvel: wp.array2d(dtype=float),
                   qfrc_bias: wp.array2d(dtype=float), M: wp.array2d(dtype=float), ref_pos: wp.vec3, site_body: int,
                   qpos_idx: wp.array(dtype=int), qvel_idx: wp.array(dtype=int), m_idx: wp.array2d(dtype=int), w: int):
        """The arm's site Jacobian [6, 7], mass block [7, 7], joints, velocities and bias forces."""
        J = mat67()
        Ma = mat77()
        q = vec7()
        qd = vec7()
        bias = vec7()
        for j in range(7):
            jp, jr = jac_dof(body_parentid, body_rootid, dof_bodyid, body_isdofancestor, subtree_com, cdof,
                             ref_pos, site_body, qvel_idx[j], w)
            for i in range(3):
                J[i, j] = jp[i]
                J[3 + i, j] = jr[i]
            for i in range(7):
                Ma[i, j] = M[w, m_idx[i, j]]
            q[j] = qpos[w, qpos_idx[j]]
            qd[j] = qvel[w, qvel_idx[j]]
            bias[j] = qfrc_bias[w, qvel_idx[j]]
        return J, Ma, q, qd, bias

    @wp.func
    def _osc_tau(J: mat67, Ma: mat77, q: vec7, qd: vec7, bias: vec7, vel: wp.vec3, wvel: wp.vec3,
                 ref_pos: wp.vec3, ref_ori: wp.mat33, gp: wp.vec3, go: wp.mat33, kp: wp.array(dtype=float),
                 kd: wp.array(dtype=float), posture: vec7, nullspace_kp: float, uncoupling: int) -> vec7:
        """``controller.osc_torques`` for one world, from the arm's terms and the end effector's
        linear and angular velocity."""
        force = wp.cw_mul(gp - ref_pos, wp.vec3(kp[0], kp[1], kp[2])) - wp.cw_mul(vel, wp.vec3(kd[0], kd[1], kd[2]))
        err = 0.5 * (wp.cross(_col(ref_ori, 0), _col(go, 0)) + wp.cross(_col(ref_ori, 1), _col(go, 1))
                     + wp.cross(_col(ref_ori, 2), _col(go, 2)))
        torque = wp.cw_mul(err, wp.vec3(kp[3], kp[4], kp[5])) - wp.cw_mul(wvel, wp.vec3(kd[3], kd[4], kd[5]))
        Minv = _inv7(Ma)
        JT = wp.transpose(J)
        lam_inv = J * Minv * JT
        lam_full = _inv6(lam_inv)
        wrench = vec6()
        if uncoupling != 0:
            Lp = wp.mat33()
            Lr = wp.mat33()
            for i in range(3):
                for j in range(3):
                    Lp[i, j] = lam_inv[i, j]
                    Lr[i, j] = lam_inv[3 + i, 3 + j]
            fp = wp.inverse(Lp) * force
            fr = wp.inverse(Lr) * torque
            for i in range(3):
                wrench[i] = fp[i]
                wrench[3 + i] = fr[i]
        else:
            ft = vec6()
            for i in range(3):
                ft[i] = force[i]
                ft[3 + i] = torque[i]
            wrench = lam_full * ft
        tau = JT * wrench + bias
        Jbar = Minv * JT * lam_full
        null = wp.identity(n=7, dtype=float) - Jbar * J
        kv = wp.sqrt(nullspace_kp) * 2.0
        pose_err = vec7()
        for j in range(7):
            pose_err[j] = nullspace_kp * (posture[j] - q[j]) - kv * qd[j]
        return tau + wp.transpose(null) * (Ma * pose_err)

    @wp.kernel(enable_backward=False)
    def osc_kernel(
        body_parentid: wp.array(dtype=int), body_rootid: wp.array(dtype=int), dof_bodyid: wp.array(dtype=int),
        body_isdofancestor: wp.array2d(dtype=int),
        subtree_com: wp.array2d(dtype=wp.vec3), cdof: wp.array2d(dtype=wp.spatial_vector),
        site_xpos: wp.array2d(dtype=wp.vec3), site_xmat: wp.array2d(dtype=wp.mat33),
        qpos: wp.array2d(dtype=float), qvel: wp.array2d(dtype=float), qfrc_bias: wp.array2d(dtype=float),
        M: wp.array2d(dtype=float),
        nv: int, site: int, site_body: int, qpos_idx: wp.array(dtype=int), qvel_idx: wp.array(dtype=int),
        m_idx: wp.array2d(dtype=int), kp: wp.array(dtype=float), kd: wp.array(dtype=float),
        initial_joint: wp.array2d(dtype=float), nullspace_kp: float, uncoupling: int,
        arm_act: wp.array(dtype=int), arm_lo: wp.array(dtype=float), arm_hi: wp.array(dtype=float),
        grip_act: wp.array(dtype=int), grip_ctrl: wp.array2d(dtype=float),
        goal_pos: wp.array(dtype=wp.vec3), goal_ori: wp.array(dtype=wp.mat33),
        ctrl: wp.array2d(dtype=float),
    ):
        """One world's OSC_POSE torques (``controller.osc_torques``), clipped into ``ctrl``."""
        w = wp.tid()
        ref_pos = site_xpos[w, site]
        ref_ori = site_xmat[w, site]
        vel = wp.vec3()
        wvel = wp.vec3()
        for dof in range(nv):  # the end effector's velocity: the full Jacobian times the full qvel
            jp, jr = jac_dof(body_parentid, body_rootid, dof_bodyid, body_isdofancestor, subtree_com, cdof,
                             ref_pos, site_body, dof, w)
            vel += jp * qvel[w, dof]
            wvel += jr * qvel[w, dof]
        J, Ma, q, qd, bias = _arm_terms(body_parentid, body_rootid, dof_bodyid, body_isdofancestor, subtree_com, cdof, qpos,
                                        qvel, qfrc_bias, M, ref_pos, site_body, qpos_idx, qvel_idx, m_idx, w)
        posture = vec7()
        for j in range(7):
            posture[j] = initial_joint[w, j]
        tau = _osc_tau(J, Ma, q, qd, bias, vel, wvel, ref_pos, ref_ori, goal_pos[w], goal_ori[w], kp, kd, posture,
                       nullspace_kp, uncoupling)
        for j in range(7):
            ctrl[w, arm_act[j]] = wp.clamp(tau[j], arm_lo[j], arm_hi[j])
        for k in range(2):
            ctrl[w, grip_act[k]] = grip_ctrl[w, k]

    # the same two kernels with adjoints, for the taped rollout (``warp_adjoint.WarpTape``)
    @wp.kernel(enable_backward=True)
    def diff_goal_kernel(site: int, site_xpos: wp.array2d(dtype=wp.vec3), site_xmat: wp.array2d(dtype=wp.mat33),
                          dpos: wp.array(dtype=wp.vec3), drot: wp.array(dtype=wp.mat33),
                          goal_pos: wp.array(dtype=wp.vec3), goal_ori: wp.array(dtype=wp.mat33)):
        w = wp.tid()
        goal_pos[w] = site_xpos[w, site] + dpos[w]
        goal_ori[w] = drot[w] * site_xmat[w, site]

    @wp.kernel(enable_backward=True)
    def diff_osc_kernel(
        body_parentid: wp.array(dtype=int), body_rootid: wp.array(dtype=int), dof_bodyid: wp.array(dtype=int),
        body_isdofancestor: wp.array2d(dtype=int),
        subtree_com: wp.array2d(dtype=wp.vec3), cdof: wp.array2d(dtype=wp.spatial_vector),
        site_xpos: wp.array2d(dtype=wp.vec3), site_xmat: wp.array2d(dtype=wp.mat33),
        qpos: wp.array2d(dtype=float), qvel: wp.array2d(dtype=float), qfrc_bias: wp.array2d(dtype=float),
        M: wp.array2d(dtype=float),
        site: int, site_body: int, qpos_idx: wp.array(dtype=int), qvel_idx: wp.array(dtype=int),
        m_idx: wp.array2d(dtype=int), kp: wp.array(dtype=float), kd: wp.array(dtype=float),
        initial_joint: wp.array2d(dtype=float), nullspace_kp: float, uncoupling: int,
        arm_act: wp.array(dtype=int), arm_lo: wp.array(dtype=float), arm_hi: wp.array(dtype=float),
        grip_act: wp.array(dtype=int), grip_ctrl: wp.array2d(dtype=float),
        goal_pos: wp.array(dtype=wp.vec3), goal_ori: wp.array(dtype=wp.mat33),
        ctrl: wp.array2d(dtype=float),
    ):
        """``osc_kernel`` with an adjoint. The end effector's velocity is the arm's Jacobian
        times the arm's joint velocities: the site's Jacobian is zero in every other column (no
        other joint moves the hand), and a loop over all of them has no adjoint in Warp."""
        w = wp.tid()
        ref_pos = site_xpos[w, site]
        ref_ori = site_xmat[w, site]
        J, Ma, q, qd, bias = _arm_terms(body_parentid, body_rootid, dof_bodyid, body_isdofancestor, subtree_com, cdof, qpos,
                                        qvel, qfrc_bias, M, ref_pos, site_body, qpos_idx, qvel_idx, m_idx, w)
        v6 = J * qd
        vel = wp.vec3(v6[0], v6[1], v6[2])
        wvel = wp.vec3(v6[3], v6[4], v6[5])
        posture = vec7()
        for j in range(7):
            posture[j] = initial_joint[w, j]
        tau = _osc_tau(J, Ma, q, qd, bias, vel, wvel, ref_pos, ref_ori, goal_pos[w], goal_ori[w], kp, kd, posture,
                       nullspace_kp, uncoupling)
        for j in range(7):
            ctrl[w, arm_act[j]] = wp.clamp(tau[j], arm_lo[j], arm_hi[j])
        for k in range(2):
            ctrl[w, grip_act[k]] = grip_ctrl[w, k]

    @wp.kernel(enable_backward=False)
    def load_kernel(idx: wp.array(dtype=int), qpos_src: wp.array2d(dtype=float), qvel_src: wp.array2d(dtype=float),
                     qacc_src: wp.array2d(dtype=float), qpos: wp.array2d(dtype=float), qvel: wp.array2d(dtype=float),
                     qacc_warmstart: wp.array2d(dtype=float)):
        """Worlds ``idx[k]`` restart from row k of the sources."""
        k = wp.tid()
        w = idx[k]
        for i in range(qpos_src.shape[1]):
            qpos[w, i] = qpos_src[k, i]
        for i in range(qvel_src.shape[1]):
            qvel[w, i] = qvel_src[k, i]
            qacc_warmstart[w, i] = qacc_src[k, i]
