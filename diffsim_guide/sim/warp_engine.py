"""Batched rollout of a scene with MuJoCo Warp: N worlds stepped together on a GPU (or the CPU).

The same contract as ``MujocoEngine.rollout`` and the same substep loop as robosuite's
lite-physics step: ``step1`` (kinematics, velocities), the OSC_POSE torques, then ``step2``,
``substeps`` times per action. The controller is a Warp kernel, one thread per world
(``warp_kernels.py``: the site Jacobian from MuJoCo Warp's ``jac_dof``, the arm's block of the
CSR mass matrix, a 7x7 Gauss-Jordan inverse, then the formulas of ``controller.osc_torques`` in
float32). The parts
that are per action and cheap (the OSC goal's delta from the scaled action, the gripper
controller's output) are computed for all worlds and steps on the host in float64, as in
``controller.py``, and uploaded once per rollout.

On a CUDA device one action step (all substeps) is captured once as a CUDA graph and replayed
per step. After each step the worlds' ``qpos``, ``qvel`` and ``qacc_warmstart`` are copied into
a device history; the state vectors are computed on the host at the end with MuJoCo C's
kinematics and the scene's ``observe`` (the same function every backend uses).

MuJoCo Warp is float32 and resolves contacts with its own (batched) solver, so it matches
robosuite to a float32 tolerance, not to 1e-9 as the C engine does; ``check-sim --engine warp``
measures it. Its first use compiles MuJoCo Warp's kernels (minutes; cached afterwards).

With MuJoCo Warp's differentiable build (the ``[warp-diff]`` extra) the engine also has an
adjoint (``adjoint``, ``has_adjoint``): the same chunk recorded on a ``wp.Tape`` and pulled back
to the actions, in ``warp_adjoint.py``, with the controller's kernels that have adjoints.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from diffsim_guide.sim.controller import ControllerParams, goal_deltas, gripper_commands
from diffsim_guide.sim.mujoco_engine import copy_data, fresh_state, physics_model
from diffsim_guide.sim.warp_kernels import IMPORT_ERROR as _IMPORT_ERROR
from diffsim_guide.sim.warp_kernels import goal_kernel, load_kernel, mjw, osc_kernel, wp
from diffsim_guide.types import Scene, SetupError, SimState

if TYPE_CHECKING:  # the adjoint imports this module
    from diffsim_guide.sim.warp_adjoint import WarpTape


def differentiable() -> bool:
    """Whether the installed MuJoCo Warp is the differentiable build (the ``[warp-diff]`` extra),
    which records its steps on a ``wp.Tape`` with adjoints."""
    # a capability of the installed package, not of this project's types: the build adds this entry point
    return wp is not None and hasattr(mjw, "make_diff_data")


def _arm_mass_index(m, qvel_idx) -> np.ndarray:
    """[7, 7] addresses into the CSR mass matrix (lower triangle, MuJoCo's ``M``) of the arm block."""
    out = np.empty((len(qvel_idx), len(qvel_idx)), np.int32)
    for a, i in enumerate(qvel_idx):
        for b, j in enumerate(qvel_idx):
            r, c = max(i, j), min(i, j)
            cols = m.M_colind[m.M_rowadr[r]:m.M_rowadr[r] + m.M_rownnz[r]]
            hit = np.nonzero(cols == c)[0]
            if len(hit) != 1:
                raise ValueError(f"mass matrix entry ({r}, {c}) is not in MuJoCo's sparsity pattern")
            out[a, b] = m.M_rowadr[r] + hit[0]
    return out


def pool_size(n: int, granule: int = 1024) -> int:
    """The batch of worlds a rollout of n worlds runs in: the next power of two up to
    ``granule``, then the next multiple of it (50 episodes' 9,650 worlds run in 10,240, not
    16,384: on a GPU that a batch this large fills, the spare worlds cost as much as real ones)."""
    n = max(1, int(n))
    return 1 << (n - 1).bit_length() if n <= granule else -(-n // granule) * granule


class WarpEngine:
    """``rollout(starts, actions, t0, snapshots)`` as ``MujocoEngine``'s, over MuJoCo Warp worlds.

    ``device``: a Warp device name ("cuda:0", "cpu"; default Warp's). ``nconmax``/``njmax``:
    contacts and constraint rows per world. ``graph``: capture an action step as a CUDA graph
    (CUDA devices only). ``iterations``: cap the constraint solver's iterations (default: the
    model's; ``results/gpu_warp_profile/`` holds what a cap bought and cost on a GPU).
    ``sensors``: compute the model's sensors at every substep (default off: nothing here reads
    them and they feed nothing back, so the physics is the same, and they are about 30 of the
    substep's 190 kernel launches, the wrist force-torque sensor's second pass over the tree).
    ``prune_parked``: step ``mujoco_engine.physics_model(scene)``, as the C engine does by
    default (off here: on 10 cases on the CPU it moved this engine's float32 deviations both
    ways, the largest end-effector one from 7.3e-4 to 1.1e-3 m, and the GPU has not run it).
    ``pool_granule`` and ``observe_on_host`` (the states observed one world at a time, on the
    host) choose the batch sizes and the observer below (``benchmarks/sim_batch.py --previous``
    times both ways). ``one_batch = True`` tells the gradient estimators to roll the nominal chunk and every
    perturbation together from the first step: on a GPU, one batch of 2*96+1 worlds costs
    about as much as one world.

    One engine serves every episode of its model (lockstep evaluation): ``rollout``'s
    ``postures`` give each world its episode's nullspace posture (``initial_joint``, the one
    controller parameter that differs between episodes). Worlds are allocated in batches of a
    power of two up to 1,024 and of a multiple of 1,024 above (``pool_size``), each with its own
    CUDA graph, and a rollout of N worlds runs in the smallest that holds N (the spare worlds
    repeat the last one), so that batches of varying size do not capture a graph each. The
    states come back through the scene's observer: its ``batch`` form, where it has one, over
    every world and step at once from the kinematics computed on the device.
    """

    one_batch = True
    threads = 1  # Warp steps the worlds on its device, not on host threads

    def __init__(self, scene: Scene, device: str | None = None, nconmax: int = 64, njmax: int = 256, graph: bool = True,
                 threads: int | None = None, iterations: int | None = None, sensors: bool = False,
                 prune_parked: bool = False, pool_granule: int = 1024, observe_on_host: bool = False):
        if wp is None:
            raise SetupError(f"the warp engine needs warp-lang and mujoco-warp ({_IMPORT_ERROR}); "
                               "pip install 'diffsim-guide[warp]'")
        if threads not in (None, 1):
            raise ValueError(f"the warp engine takes no host threads (got {threads}): Warp steps its worlds on its device")
        if not isinstance(scene.controller, ControllerParams):
            raise ValueError("the warp engine runs robosuite's OSC_POSE and gripper controllers as Warp kernels; "
                             f"this scene's controller is a {type(scene.controller).__name__}: use the mujoco engine")
        wp.init()
        self.scene, self.m = scene, scene.model
        self.device = wp.get_device(device)
        self.graph = graph and self.device.is_cuda
        self.nconmax, self.njmax = nconmax, njmax
        self.pool_granule, self.observe_on_host = int(pool_granule), bool(observe_on_host)
        p = scene.controller
        self.p = p
        with wp.ScopedDevice(self.device):
            physics = physics_model(scene, prune_parked)
            if not sensors and physics.nsensor:
                physics = copy.copy(physics)
                physics.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
            self.physics = physics
            self.mw = mjw.put_model(physics)
            if iterations is not None:  # a cap on the constraint solver's iterations (the model's: 100)
                self.mw.opt.iterations = int(iterations)
            self.c = self._controller_arrays(p)
        self.n = 0
        self._pools: dict[int, dict] = {}  # batch size (a power of two) -> its worlds and graph
        self._graph = None
        self.scratch = mujoco.MjData(self.m)
        self._tape: WarpTape | None = None  # the taped rollout, built on the first adjoint
        self.has_adjoint = differentiable()

    def _controller_arrays(self, p) -> dict:
        def i32(a):
            return wp.array(np.asarray(a, np.int32), dtype=int)

        def f32(a):
            return wp.array(np.asarray(a, np.float32), dtype=float)

        return dict(
            nv=self.m.nv, site=int(p.eef_site), site_body=int(self.m.site_bodyid[p.eef_site]),
            qpos_idx=i32(p.qpos_idx), qvel_idx=i32(p.qvel_idx),
            m_idx=wp.array(_arm_mass_index(self.m, p.qvel_idx), dtype=int), kp=f32(p.kp), kd=f32(p.kd),
            nullspace_kp=float(p.nullspace_kp), uncoupling=int(p.uncoupling),
            arm_act=i32(p.arm_actuators), arm_lo=f32(p.arm_ctrl_range[:, 0]), arm_hi=f32(p.arm_ctrl_range[:, 1]),
            grip_act=i32(p.grip_actuators),
        )

    def set_scene(self, scene: Scene):
        """The same model with another episode's controller parameters: new values into the same
        device arrays, so that a captured graph stays valid."""
        if scene.model is not self.m:
            raise ValueError("set_scene keeps the model: build a new engine for another model")
        controller = scene.controller
        if not isinstance(controller, ControllerParams):
            raise ValueError(f"the warp engine runs OSC_POSE scenes, not a {type(controller).__name__}")
        with wp.ScopedDevice(self.device):
            new = self._controller_arrays(controller)
        for k, v in new.items():
            if isinstance(v, wp.array):
                self.c[k].assign(v)
            elif v != self.c[k]:
                raise ValueError(f"controller parameter {k} changed ({self.c[k]} -> {v}): build a new engine")
        self.scene, self.p = scene, controller

    # -- worlds ---------------------------------------------------------------------------------------
    def _ensure(self, n: int, start: SimState):
        """Select (allocating it the first time) the batch of worlds that holds n (``pool_size``),
        with its action step captured as a graph."""
        cap = pool_size(n, self.pool_granule)
        if cap == self.n:
            return
        if cap not in self._pools:
            with wp.ScopedDevice(self.device):
                pool = dict(
                    d=mjw.put_data(self.physics, start.data, nworld=cap, nconmax=self.nconmax, njmax=self.njmax),
                    dpos=wp.zeros(cap, dtype=wp.vec3), drot=wp.zeros(cap, dtype=wp.mat33),
                    grip=wp.zeros((cap, 2), dtype=float), goal_pos=wp.zeros(cap, dtype=wp.vec3),
                    goal_ori=wp.zeros(cap, dtype=wp.mat33), posture=wp.zeros((cap, 7), dtype=float), graph=None)
                self._pools[cap] = pool
                self._use(cap)
                if self.graph:
                    # a first, uncaptured run loads every kernel; it steps the worlds, which is harmless:
                    # every rollout loads its worlds' states before their first step
                    self._substeps()
                    with wp.ScopedCapture(device=self.device) as cap_:
                        self._substeps()
                    pool["graph"] = cap_.graph
        self._use(cap)

    def _use(self, cap: int):
        pool = self._pools[cap]
        self.n = cap
        self.d, self.dpos, self.drot, self.grip = pool["d"], pool["dpos"], pool["drot"], pool["grip"]
        self.goal_pos, self.goal_ori, self.posture, self._graph = pool["goal_pos"], pool["goal_ori"], pool["posture"], pool["graph"]

    def _substeps(self):
        m, d, c = self.mw, self.d, self.c
        for s in range(self.scene.substeps):
            mjw.step1(m, d)
            if s == 0:
                wp.launch(goal_kernel, dim=self.n, inputs=[c["site"], d.site_xpos, d.site_xmat, self.dpos, self.drot,
                                                            self.goal_pos, self.goal_ori])
            wp.launch(osc_kernel, dim=self.n, inputs=[
                m.body_parentid, m.body_rootid, m.dof_bodyid, m.body_isdofancestor, d.subtree_com, d.cdof,
                d.site_xpos, d.site_xmat, d.qpos, d.qvel, d.qfrc_bias, d.M,
                c["nv"], c["site"], c["site_body"], c["qpos_idx"], c["qvel_idx"], c["m_idx"], c["kp"], c["kd"],
                self.posture, c["nullspace_kp"], c["uncoupling"], c["arm_act"], c["arm_lo"], c["arm_hi"],
                c["grip_act"], self.grip, self.goal_pos, self.goal_ori, d.ctrl])
            mjw.step2(m, d)
        # the end state's kinematics for the observer (the next step1 computes the same again)
        mjw.kinematics(m, d)

    def _action_step(self):
        if self._graph is not None:
            wp.capture_launch(self._graph)
        else:
            self._substeps()

    def _load(self, worlds: np.ndarray, starts: list[SimState]):
        qpos = np.stack([s.data.qpos for s in starts]).astype(np.float32)
        qvel = np.stack([s.data.qvel for s in starts]).astype(np.float32)
        qacc = np.stack([s.data.qacc_warmstart for s in starts]).astype(np.float32)
        with wp.ScopedDevice(self.device):
            wp.launch(load_kernel, dim=len(worlds), inputs=[wp.array(worlds.astype(np.int32), dtype=int),
                      wp.array(qpos, dtype=float), wp.array(qvel, dtype=float), wp.array(qacc, dtype=float),
                      self.d.qpos, self.d.qvel, self.d.qacc_warmstart])

    # -- the adjoint ----------------------------------------------------------------------------------
    def adjoint(self, starts, actions: np.ndarray, postures=None):
        """Reverse mode through the chunk (``warp_adjoint.WarpTape``): actions [N, H, A] ->
        (states [N, H, D], pullback ``g [N, H, D] -> [N, H, A]``). Needs MuJoCo Warp's
        differentiable build (the ``[warp-diff]`` extra)."""
        if not self.has_adjoint:
            raise NotImplementedError("this MuJoCo Warp has no adjoints: pip install -e '.[warp-diff]' "
                                      "(the differentiable build), or estimate the gradient (fd or smooth)")
        if self._tape is None:
            from diffsim_guide.sim.warp_adjoint import WarpTape

            self._tape = WarpTape(self)
        return self._tape.adjoint(starts, actions, postures)

    # -- the rollout ----------------------------------------------------------------------------------
    def rollout(self, starts, actions: np.ndarray, t0=None, snapshots: bool = False, postures=None):
        """Roll N worlds: actions [N, H, A] -> states [N, H, D] after each action (see
        ``MujocoEngine.rollout``; entries before ``t0[i]`` are NaN). ``postures`` [N, 7]: each
        world's nullspace posture (default: this engine's scene's)."""
        N, H, _ = actions.shape
        starts = [starts] * N if isinstance(starts, SimState) else list(starts)
        t0 = np.zeros(N, int) if t0 is None else np.asarray(t0, int)
        postures = np.broadcast_to(self.p.initial_joint if postures is None else postures, (N, 7))
        self._ensure(N, starts[0])
        pad = self.n - N  # the batch's spare worlds repeat the last one; their results are dropped
        if pad:
            starts = starts + [starts[-1]] * pad
            actions = np.concatenate([actions, np.repeat(actions[-1:], pad, 0)])
            t0 = np.concatenate([t0, np.repeat(t0[-1:], pad)])
            postures = np.concatenate([postures, np.repeat(postures[-1:], pad, 0)])
        return self._rollout(starts, actions, t0, snapshots, postures, N)

    def _rollout(self, starts, actions, t0, snapshots, postures, n_real):
        N, H, _ = actions.shape
        p = self.p
        # per action, on the host in float64: the goal's deltas in the world frame, the gripper's ctrl
        Ro = p.origin_ori
        d_pos, rot = goal_deltas(p, actions[..., :6].reshape(-1, 6))
        dpos = (d_pos @ Ro.T).reshape(N, H, 3)
        drot = (Ro @ rot @ Ro.T).reshape(N, H, 3, 3)
        # the gripper controller's output and its accumulated action after each step
        grip_ctrl, grip_cur = gripper_commands(p, [s.controller_state for s in starts], actions[..., 6], t0)
        grip_ctrl = np.clip(grip_ctrl, p.grip_ctrl_range[:, 0], p.grip_ctrl_range[:, 1])
        T0 = int(t0.min())
        # the observer's batched form reads the worlds' kinematics from the device; with
        # observe_on_host, each world's state is observed on the host from fresh kinematics, one at a time
        observe_batch = None if self.observe_on_host else self.scene.observe.batch
        with wp.ScopedDevice(self.device):
            # every step's inputs go up once, and every step's state stays on the device until the
            # end: the loop only queues copies and graph launches, and the host waits once
            inputs = [(self.dpos, wp.array(dpos.transpose(1, 0, 2).astype(np.float32), dtype=wp.vec3)),
                      (self.drot, wp.array(drot.transpose(1, 0, 2, 3).astype(np.float32), dtype=wp.mat33)),
                      (self.grip, wp.array(grip_ctrl.transpose(1, 0, 2).astype(np.float32), dtype=float))]
            self.posture.assign(wp.array(np.ascontiguousarray(postures, np.float32), dtype=float))
            sources = {"qpos": self.d.qpos, "qvel": self.d.qvel, "qacc": self.d.qacc_warmstart}
            if observe_batch is not None:
                sources.update(xpos=self.d.xpos, xquat=self.d.xquat, site_xpos=self.d.site_xpos)
            dev_hist = {k: wp.empty((H, *src.shape), dtype=src.dtype) for k, src in sources.items()}
            for t in range(T0, H):
                fresh = np.nonzero(t0 == t)[0]
                if len(fresh):
                    self._load(fresh, [starts[i] for i in fresh])
                for dst, all_steps in inputs:
                    wp.copy(dst, all_steps[t])
                self._action_step()
                for k, src in sources.items():
                    wp.copy(dev_hist[k][t], src)
            hist = {k: v.numpy() for k, v in dev_hist.items()}  # the one wait for the device
        out = np.full((n_real, H, self.scene.state_dim), np.nan)
        if observe_batch is not None:  # every step of every real world at once
            k = H - T0
            flat = [hist[key][T0:, :n_real].astype(np.float64).reshape(k * n_real, *hist[key].shape[2:])
                    for key in ("xpos", "xquat", "site_xpos", "qpos", "qvel")]
            states = observe_batch(*flat)
            out[:, T0:] = states.reshape(k, n_real, -1).transpose(1, 0, 2)
            out[np.arange(H)[None, :] < t0[:n_real, None]] = np.nan
        else:
            for i in range(n_real):
                for t in range(t0[i], H):
                    out[i, t] = fresh_state(self.scene, self.scratch, hist["qpos"][t, i], hist["qvel"][t, i])
        if not snapshots:
            return out
        snaps = [starts[0] if t == t0[0] else self._snapshot(starts[0], hist, grip_cur, t - 1) for t in range(t0[0], H)]
        return out, [None] * int(t0[0]) + snaps

    def _snapshot(self, like: SimState, hist, grip_cur, t: int) -> SimState:
        """World 0's state after step t as a SimState (a copy of ``like`` with its physics state)."""
        d = copy_data(self.m, like.data)
        d.qpos[:] = hist["qpos"][t, 0]
        d.qvel[:] = hist["qvel"][t, 0]
        d.qacc_warmstart[:] = hist["qacc"][t, 0]
        return SimState(d, grip_cur[0, t].copy())

