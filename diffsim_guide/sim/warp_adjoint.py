"""Reverse-mode gradients of a Warp engine's chunk rollout: MuJoCo Warp's differentiable build.

The build behind upstream PR #1423 (``mujoco-warp`` 3.10.0.2, the ``[warp-diff]`` extra) records
``step1`` and ``step2`` on a ``wp.Tape`` with custom adjoints (the constraint solver by implicit
differentiation) and gives each substep fresh intermediate arrays, so that one tape holds a
whole rollout. ``WarpTape`` records the engine's chunk on it, exactly as ``WarpEngine`` steps it:
per action, the goal from the pose the controller reads at the first substep, then at every
substep ``step1``, the OSC_POSE torques (the same Warp functions as the forward kernel), the
gripper's commands, ``step2``. Each action's state is read from the kinematics of the next
substep's ``step1`` (the last one's from one more ``step1``), so that no recorded array is
overwritten after it is read.

The pullback of a cotangent g [N, H, D] on the states runs in three pieces:

1. torch: the scene's observer (``Scene.observe.batch`` over torch, ``TORCH``) from the
   recorded kinematics to the state vectors, differentiated by autograd;
2. Warp: ``tape.backward`` from those kinematics to the goal's per-action deltas (the position
   delta and the rotation, in the world frame), through every substep;
3. torch: ``goal_deltas_torch`` from the deltas to the actions (robosuite's clip and scale, and
   the axis-angle rotation, smooth at zero).

The gripper's action goes through ``sign`` (its derivative is zero), and the nullspace posture
and the starting state are constants. Everything on the tape is float32, as the engine is.

A fix to the build, scoped to the recording (``single_cinert_adjoint``): at commit ``eeac6f2``
the composite inertia ``cinert`` gets two adjoints, Warp's own of the ``_cinert`` kernel (its
module compiles backward kernels) and a hand-written one recorded beside it, so every gradient
through the inertias (the mass matrix, the bias forces, hence the whole state Jacobian under
large torques) counts that part twice. Measured on the Can scene (``benchmarks/warp_adjoint.py
--check``): the gradient of the mass matrix against qpos had cosine 0.74 and norm ratio 4.3 to
central differences, and d qvel(25 substeps) / d qpos0 under torques of 40 Nm ratio 1.26; with
the hand-written one left out, both agree to cosine 0.99999.
"""

from __future__ import annotations

import contextlib
import warnings

import numpy as np
import torch

from diffsim_guide.sim.controller import ControllerParams, goal_deltas, gripper_commands


@contextlib.contextmanager
def single_cinert_adjoint():
    """Record the inertias' adjoint once (Warp's own of ``_cinert``), not twice (see the
    module's docstring), while the block runs; the build is restored after it."""
    from mujoco_warp._src import smooth

    recorder = smooth._record_cinert_adjoint
    smooth._record_cinert_adjoint = lambda *args, **kwargs: None
    try:
        yield
    finally:
        smooth._record_cinert_adjoint = recorder


class TorchArrays:
    """The array operations the observers' batched form uses (``xp``), over torch tensors."""

    moveaxis = staticmethod(torch.moveaxis)
    stack = staticmethod(torch.stack)
    concatenate = staticmethod(torch.cat)
    cross = staticmethod(lambda a, b: torch.linalg.cross(a, b))

    @staticmethod
    def asarray(x):
        return torch.as_tensor(x, dtype=torch.float64)


TORCH = TorchArrays()


def goal_deltas_torch(p: ControllerParams, arm_action: torch.Tensor):
    """``controller.goal_deltas`` in torch, differentiable (the rotation by Rodrigues' formula,
    smooth at a zero rotation): arm_action [..., 6] -> (position delta [..., 3], rotation [..., 3, 3])
    in the controller's frame. Its values agree with the bit-exact numpy version to float
    rounding; the engines use it for derivatives only."""
    t = lambda x: torch.as_tensor(np.asarray(x, float), dtype=arm_action.dtype)  # noqa: E731
    lo, hi = t(p.input_min), t(p.input_max)
    scale = (t(p.output_max) - t(p.output_min)).abs() / (hi - lo).abs()
    d = (torch.clamp(arm_action, lo, hi) - (hi + lo) / 2.0) * scale + (t(p.output_max) + t(p.output_min)) / 2.0
    v = d[..., 3:6]
    theta2 = (v * v).sum(-1, keepdim=True)[..., None]
    theta = torch.sqrt(theta2 + 1e-30)
    small = theta2 < 1e-12
    sinc = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    cosc = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / (theta2 + 1e-30))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = torch.zeros_like(x)
    K = torch.stack([torch.stack([zero, -z, y], -1), torch.stack([z, zero, -x], -1),
                     torch.stack([-y, x, zero], -1)], -2)
    eye = torch.eye(3, dtype=arm_action.dtype).expand(K.shape)
    return d[..., :3], eye + sinc * K + cosc * (K @ K)


class WarpTape:
    """The differentiable rollout of one ``WarpEngine``'s scene: ``adjoint(starts, actions,
    postures)`` -> (states [N, H, D], pullback). Worlds are allocated per batch size N and kept."""

    def __init__(self, engine):
        import mujoco_warp as mjw
        import warp as wp

        from diffsim_guide.sim.warp_kernels import diff_goal_kernel, diff_osc_kernel

        self.wp, self.mjw, self.engine = wp, mjw, engine
        self._goal, self._osc = diff_goal_kernel, diff_osc_kernel
        self._data: dict[int, object] = {}

    def _worlds(self, n: int, start):
        if n not in self._data:
            e = self.engine
            with self.wp.ScopedDevice(e.device):
                d = self.mjw.put_data(e.physics, start.data, nworld=n, nconmax=e.nconmax, njmax=e.njmax)
                self.mjw.enable_grad(d)  # compiles the gradient path's modules with backward kernels
            self._data[n] = d
        return self._data[n]

    def adjoint(self, starts, actions: np.ndarray, postures=None):
        """actions [N, H, A] from one SimState each (``starts``), or one for all -> (states
        [N, H, D] as the engine's ``rollout`` gives them, pullback ``g [N, H, D] -> [N, H, A]``):
        one taped forward pass here, one backward pass per pullback call."""
        wp, mjw, e = self.wp, self.mjw, self.engine
        p = e.p
        N, H, _ = actions.shape
        starts = [starts] * N if not isinstance(starts, (list, tuple)) else list(starts)
        postures = np.broadcast_to(p.initial_joint if postures is None else postures, (N, 7))
        Ro = p.origin_ori
        d_pos, rot = goal_deltas(p, actions[..., :6].reshape(-1, 6))
        dpos = (d_pos @ Ro.T).reshape(N, H, 3)
        drot = (Ro @ rot @ Ro.T).reshape(N, H, 3, 3)
        grip_ctrl, _ = gripper_commands(p, [s.controller_state for s in starts], actions[..., 6], np.zeros(N, int))
        grip_ctrl = np.clip(grip_ctrl, p.grip_ctrl_range[:, 0], p.grip_ctrl_range[:, 1])
        c = e.c
        with wp.ScopedDevice(e.device):
            d = self._worlds(N, starts[0])
            m = e.mw
            qpos = np.stack([s.data.qpos for s in starts]).astype(np.float32)
            qvel = np.stack([s.data.qvel for s in starts]).astype(np.float32)
            qacc = np.stack([s.data.qacc_warmstart for s in starts]).astype(np.float32)
            d.qpos, d.qvel = wp.array(qpos, dtype=float, requires_grad=True), wp.array(qvel, dtype=float, requires_grad=True)
            d.qacc_warmstart.assign(wp.array(qacc, dtype=float))
            posture = wp.array(np.ascontiguousarray(postures, np.float32), dtype=float)
            dpos_w = [wp.array(dpos[:, t].astype(np.float32), dtype=wp.vec3, requires_grad=True) for t in range(H)]
            drot_w = [wp.array(drot[:, t].astype(np.float32), dtype=wp.mat33, requires_grad=True) for t in range(H)]
            grip_w = [wp.array(grip_ctrl[:, t].astype(np.float32), dtype=float) for t in range(H)]
            keys = ("xpos", "xquat", "site_xpos", "qpos", "qvel")
            hist: list[dict] = []
            tape = wp.Tape()
            with tape, single_cinert_adjoint():
                for t in range(H + 1):
                    mjw.step1(m, d)
                    if t:  # the previous action's end state, from this substep's fresh kinematics
                        # the taped Data's fields by name
                        hist.append({k: wp.clone(getattr(d, k), requires_grad=True) for k in keys})
                    if t == H:
                        break
                    goal_pos = wp.zeros(N, dtype=wp.vec3, requires_grad=True)
                    goal_ori = wp.zeros(N, dtype=wp.mat33, requires_grad=True)
                    wp.launch(self._goal, dim=N, inputs=[c["site"], d.site_xpos, d.site_xmat, dpos_w[t], drot_w[t]],
                              outputs=[goal_pos, goal_ori])
                    for s in range(e.scene.substeps):
                        if s:
                            mjw.step1(m, d)
                        d.ctrl = wp.zeros_like(d.ctrl, requires_grad=True)  # one per substep (a tape reads it back)
                        wp.launch(self._osc, dim=N, inputs=[
                            m.body_parentid, m.body_rootid, m.dof_bodyid, m.body_isdofancestor, d.subtree_com, d.cdof,
                            d.site_xpos, d.site_xmat, d.qpos, d.qvel, d.qfrc_bias, d.M,
                            c["site"], c["site_body"], c["qpos_idx"], c["qvel_idx"], c["m_idx"], c["kp"], c["kd"],
                            posture, c["nullspace_kp"], c["uncoupling"], c["arm_act"], c["arm_lo"], c["arm_hi"],
                            c["grip_act"], grip_w[t], goal_pos, goal_ori], outputs=[d.ctrl])
                        mjw.step2(m, d)
            kin = {k: torch.as_tensor(np.stack([h[k].numpy() for h in hist]), dtype=torch.float64).requires_grad_(True)
                   for k in keys}  # [H, N, ...]
        with torch.enable_grad():  # called inside autograd Functions, where torch records nothing by default
            flat = [kin[k].reshape(H * N, *kin[k].shape[2:]) for k in keys]
            states = e.scene.observe.batch(*flat, xp=TORCH).reshape(H, N, -1).transpose(0, 1)  # [N, H, D]
        a_t = torch.as_tensor(actions[..., :6], dtype=torch.float64)

        @torch.enable_grad()
        def pullback(g: np.ndarray) -> np.ndarray:
            g_kin = torch.autograd.grad(states, [kin[k] for k in keys], torch.as_tensor(g, dtype=torch.float64),
                                        retain_graph=True, allow_unused=True)
            with wp.ScopedDevice(e.device):
                tape.zero()
                grads = {}
                for k, gk in zip(keys, g_kin):
                    if gk is None:
                        continue
                    gk_np = gk.numpy().astype(np.float32)
                    for t, h in enumerate(hist):
                        grads[h[k]] = wp.array(gk_np[t], dtype=h[k].dtype)
                with warnings.catch_warnings():
                    # the collision and constraint-assembly kernels have no adjoint by design: the backward
                    # pass holds the contact set fixed and differentiates the solver implicitly
                    warnings.filterwarnings("ignore", message="Running the tape backwards may produce incorrect")
                    tape.backward(grads=grads)
                g_dpos = np.stack([x.grad.numpy() for x in dpos_w], 1).astype(np.float64)  # [N, H, 3]
                g_drot = np.stack([x.grad.numpy() for x in drot_w], 1).astype(np.float64)  # [N, H, 3, 3]
            a = a_t.clone().requires_grad_(True)
            Rt = torch.as_tensor(Ro, dtype=torch.float64)
            dp, R = goal_deltas_torch(p, a)
            ga, = torch.autograd.grad([dp @ Rt.T, Rt @ R @ Rt.T], a,
                                      [torch.as_tensor(g_dpos), torch.as_tensor(g_drot)])
            out = np.zeros(actions.shape)
            out[..., :6] = ga.numpy()
            return out

        return states.detach().numpy(), pullback
