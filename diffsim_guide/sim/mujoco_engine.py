"""Batched rollout of a scene with MuJoCo's C engine: N worlds.

Each 20 Hz action is ``substeps`` physics steps, split as robosuite's lite-physics loop does:
``mj_step1`` (kinematics and velocities at the current state), the controllers recomputed from
that, then ``mj_step2``. Two controller paths give the same result: ``compiled=True`` (the
default) runs each world's whole action step in compiled code (``sim/compiled.py``), worlds
spread over a thread pool (MuJoCo's calls and the compiled controller release the GIL, the
Python between them does not: on 2 cores the second thread has not been seen to help);
``compiled=False`` runs the numpy reference of ``sim/controller.py`` batched over worlds.
Where the compiled loop calls libmujoco itself (``native``), a rollout without snapshots runs
each world's whole chunk in one compiled call; with snapshots (world 0's state before every
step, for the finite differences) it steps all worlds action by action. Both give the same
states to the bit.
"""

from __future__ import annotations

import copy
import os
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from diffsim_guide.sim.controller import (
    ControllerParams,
    goal_deltas,
    goal_from_deltas,
    gripper_commands,
    gripper_step,
    osc_torques,
)
from diffsim_guide.types import DirectControl, Scene, SimState


def fresh_state(scene: Scene, scratch: mujoco.MjData, qpos, qvel) -> np.ndarray:
    """The scene's state vector of a physics state (qpos, qvel), from fresh kinematics computed
    on ``scratch`` (so that a world's own, stale kinematics stay as its controller expects)."""
    scratch.qpos[:] = qpos
    scratch.qvel[:] = qvel
    mujoco.mj_kinematics(scene.model, scratch)
    mujoco.mj_comPos(scene.model, scratch)
    return scene.observe(scene.model, scratch)


def physics_model(scene: Scene, prune_parked: bool = True) -> mujoco.MjModel:
    """The model the engines step: the scene's, or with ``prune_parked`` a copy in which the
    parked bodies collide with nothing (they sink through the floor, about 3 m over a chunk,
    touching nothing), the same sizes and state layout. In most live states they rest on the
    floor with more than half of the scene's contacts; without them MuJoCo's solver has less
    to do, and the can's and the arm's rollouts stay as close to robosuite's as before
    (RESULTS.md, "Simulator fidelity": 1.22x faster from live states). Every rollout restarts them from the live state."""
    if not prune_parked or not scene.parked_bodies:
        return scene.model
    m = copy.copy(scene.model)
    ids = list(scene.parked_bodies)
    off = np.isin(m.geom_bodyid, ids)
    m.geom_contype[off] = 0
    m.geom_conaffinity[off] = 0
    return m


def model_hash(m: mujoco.MjModel):
    """A sha1 of the model's content (MuJoCo's binary model), for callers to extend and digest:
    robosuite's resets rebuild equal models as new objects."""
    import hashlib

    buf = np.empty(mujoco.mj_sizeModel(m), np.uint8)
    mujoco.mj_saveModel(m, None, buf)
    return hashlib.sha1(buf.tobytes())


def copy_data(m: mujoco.MjModel, d: mujoco.MjData) -> mujoco.MjData:
    out = mujoco.MjData(m)
    mujoco.mj_copyData(out, m, d)
    return out


class MujocoEngine:
    """The ``Engine`` of MuJoCo's C library (see ``diffsim_guide.types.Engine``)."""

    one_batch = False  # worlds cost their count: finite differences re-simulate from each step
    has_adjoint = False  # MuJoCo C has no reverse mode: its gradient is estimated (sim/gradients.py)

    def __init__(self, scene: Scene, threads: int | None = None, compiled: bool | None = None,
                 prune_parked: bool = True):
        """``compiled``: the numba controller (True), the numpy one (False), or the numba one
        where numba is installed (None, the default). ``prune_parked``: step
        ``physics_model(scene)``, the parked bodies switched off (False: the scene as it is)."""
        if compiled is None:
            try:
                import numba  # noqa: F401
            except ImportError:
                compiled = False
            else:
                compiled = True
        self.scene = scene
        self.m = physics_model(scene, prune_parked)
        self.use_compiled = compiled
        self.set_scene(scene)
        self.worlds: list[mujoco.MjData] = []
        self.scratch = mujoco.MjData(self.m)
        self.threads = threads or min(4, os.cpu_count() or 1)
        self.pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        nv = self.m.nv
        self._jacp = np.zeros((3, nv))
        self._jacr = np.zeros((3, nv))
        self._M = np.zeros((nv, nv))

    def set_scene(self, scene: Scene):
        """The same model with another episode's controller parameters (robosuite randomizes the
        robot's initial joints, the controller's nullspace posture, at every reset)."""
        if scene.model is not self.scene.model:
            raise ValueError("set_scene keeps the model: build a new engine for another model")
        self.scene = scene
        if self.use_compiled and isinstance(scene.controller, ControllerParams):
            from diffsim_guide.sim.compiled import (
                CompiledController,  # numba, imported only when used
            )

            self.compiled: CompiledController | None = CompiledController(self.m, scene.controller)
        else:
            self.compiled = None

    def _ensure(self, n: int):
        while len(self.worlds) < n:
            self.worlds.append(mujoco.MjData(self.m))

    def adjoint(self, starts, actions: np.ndarray, postures=None):
        raise NotImplementedError("MuJoCo's C engine has no adjoint: estimate its gradient (fd or smooth)")

    def rollout(self, starts, actions: np.ndarray, t0=None, snapshots: bool = False, postures=None):
        """Roll N worlds: actions [N, H, A] -> states [N, H, D] after each action.

        ``starts``: one SimState for all worlds, or one per world. World i begins at step
        ``t0[i]`` (default 0) from its start, so a perturbation at step k re-simulates only
        steps k..H-1; entries before ``t0[i]`` are NaN. With ``snapshots``, also returns world
        0's SimState before every step (to start perturbed worlds from). ``postures``: this
        engine serves one episode, so only its own scene's posture (or None).
        """
        if postures is not None and isinstance(self.scene.controller, ControllerParams) and \
                not np.allclose(postures, self.scene.controller.initial_joint, rtol=0, atol=0):
            raise ValueError("the mujoco engine serves one episode: build an engine per episode for other postures")
        N, H, _ = actions.shape
        starts = [starts] * N if isinstance(starts, SimState) else list(starts)
        t0 = np.zeros(N, int) if t0 is None else np.asarray(t0, int)
        self._ensure(N)
        p = self.scene.controller
        if isinstance(p, DirectControl):
            return self._rollout_direct(starts, actions, t0, snapshots)
        # the goal's deltas depend on the actions alone: the whole batch at once
        d_pos, rot = goal_deltas(p, actions[..., :6].reshape(-1, 6))
        goal = d_pos.reshape(N, H, 3), rot.reshape(N, H, 3, 3)
        if not snapshots and self.compiled is not None and self.compiled.native:
            return self._rollout_chunks(starts, actions, goal, t0)
        grip = np.zeros((N, 2))
        out = np.full((N, H, self.scene.state_dim), np.nan)
        snaps = []
        for t in range(int(t0.min()), H):
            for i in np.nonzero(t0 == t)[0]:
                mujoco.mj_copyData(self.worlds[i], self.m, starts[i].data)
                grip[i] = starts[i].controller_state
            act = np.nonzero(t0 <= t)[0]
            if snapshots:
                snaps.append(SimState(copy_data(self.m, self.worlds[0]), grip[0].copy()))
            worlds = [self.worlds[i] for i in act]
            grip[act], grip_ctrl = gripper_step(p, grip[act], actions[act, t, 6])
            action_step = self._compiled_step if self.compiled is not None else self._numpy_step
            action_step(worlds, (goal[0][act, t], goal[1][act, t]), grip_ctrl)
            for k, i in enumerate(act):
                out[i, t] = self._observe(worlds[k])
        return (out, snaps) if snapshots else out

    def _rollout_chunks(self, starts, actions, goal, t0):
        """``rollout`` without snapshots, each world's whole chunk in one native call (worlds
        spread over the threads; goal: the ``goal_deltas`` of every world and step). The gripper
        controller does not depend on the physics, so its commands for every step are computed
        first."""
        N, H, _ = actions.shape
        cc, n_sub = self.compiled, self.scene.substeps
        grip_ctrl, _ = gripper_commands(self.scene.controller, [s.controller_state for s in starts],
                                        actions[..., 6], t0)
        d_pos, rot = goal
        hist = [None] * N

        def run(part):
            buf = cc.scratch()
            for i in part:
                d = self.worlds[i]
                mujoco.mj_copyData(d, self.m, starts[i].data)
                hist[i] = cc.chunk(d, d_pos[i], rot[i], grip_ctrl[i], int(t0[i]), n_sub, buf)

        # the threads' parts get worlds of every start step alike (a perturbation at step k
        # re-simulates H - k steps): dealt round-robin from the order of their start steps
        order = np.argsort(t0, kind="stable")
        self._in_chunks([int(i) for j in range(self.threads) for i in order[j::self.threads]], run, min_parallel=2)
        out = np.full((N, H, self.scene.state_dim), np.nan)
        for i, (qpos, qvel) in enumerate(hist):  # observations on this thread: one scratch MjData
            for t in range(t0[i], H):
                out[i, t] = fresh_state(self.scene, self.scratch, qpos[t], qvel[t])
        return out

    def _rollout_direct(self, starts, actions, t0, snapshots):
        """``rollout`` for a scene whose actions drive its actuators directly (``DirectControl``)."""
        N, H, _ = actions.shape
        p, m = self.scene.controller, self.m
        lo, hi = p.ctrl_range[:, 0], p.ctrl_range[:, 1]
        ctrl = lo + (np.clip(actions, -1.0, 1.0) + 1.0) / 2.0 * (hi - lo)  # [N, H, A]
        out = np.full((N, H, self.scene.state_dim), np.nan)
        snaps = []
        for t in range(int(t0.min()), H):
            for i in np.nonzero(t0 == t)[0]:
                mujoco.mj_copyData(self.worlds[i], m, starts[i].data)
            if snapshots:
                snaps.append(SimState(copy_data(m, self.worlds[0]), np.zeros(0)))
            for i in np.nonzero(t0 <= t)[0]:
                d = self.worlds[i]
                d.ctrl[p.actuators] = ctrl[i, t]
                mujoco.mj_step(m, d, self.scene.substeps)
                out[i, t] = self._observe(d)
        return (out, snaps) if snapshots else out

    def _read(self, worlds):
        p, m = self.scene.controller, self.m
        N = len(worlds)
        nv = m.nv
        ref_pos = np.empty((N, 3))
        ref_ori = np.empty((N, 3, 3))
        Jp = np.empty((N, 3, nv))
        Jr = np.empty((N, 3, nv))
        M = np.empty((N, 7, 7))
        bias = np.empty((N, 7))
        q = np.empty((N, 7))
        qd = np.empty((N, 7))
        qv = np.empty((N, nv))
        for i, d in enumerate(worlds):
            ref_pos[i] = d.site_xpos[p.eef_site]
            ref_ori[i] = d.site_xmat[p.eef_site].reshape(3, 3)
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, p.eef_site)
            Jp[i], Jr[i] = self._jacp, self._jacr
            mujoco.mj_fullM(m, self._M, d.qM)
            M[i] = self._M[np.ix_(p.qvel_idx, p.qvel_idx)]
            bias[i] = d.qfrc_bias[p.qvel_idx]
            q[i] = d.qpos[p.qpos_idx]
            qd[i] = d.qvel[p.qvel_idx]
            qv[i] = d.qvel
        J = np.concatenate([Jp[:, :, p.qvel_idx], Jr[:, :, p.qvel_idx]], 1)
        return ref_pos, ref_ori, J, M, bias, q, qd, qv, Jp, Jr

    def _numpy_step(self, worlds, goal, grip_ctrl):
        """One action for every world (goal: the arm actions' ``goal_deltas``): the batched numpy
        controller between MuJoCo's calls."""
        p = self.scene.controller
        d_pos, rot = goal
        gc = np.clip(grip_ctrl, p.grip_ctrl_range[:, 0], p.grip_ctrl_range[:, 1])
        goal_pos = goal_ori = None
        for s in range(self.scene.substeps):
            self._step(worlds, mujoco.mj_step1)
            ref_pos, ref_ori, J, M, bias, q, qd, qv, Jp, Jr = self._read(worlds)
            if s == 0:
                goal_pos, goal_ori = goal_from_deltas(p, ref_pos, ref_ori, d_pos, rot)
            tau = osc_torques(p, goal_pos, goal_ori, ref_pos, ref_ori, J, M, bias, q, qd, qv, Jp, Jr)
            tau = np.clip(tau, p.arm_ctrl_range[:, 0], p.arm_ctrl_range[:, 1])
            for k, d in enumerate(worlds):
                d.ctrl[p.arm_actuators] = tau[k]
                d.ctrl[p.grip_actuators] = gc[k]
            self._step(worlds, mujoco.mj_step2)

    def _compiled_step(self, worlds, goal, grip_ctrl):
        """One action for every world: each world's whole action step in compiled code."""
        cc, n_sub = self.compiled, self.scene.substeps

        def run(part):
            buf = cc.scratch()
            for k in part:
                cc.action_step(worlds[k], goal[0][k], goal[1][k], grip_ctrl[k], n_sub, buf)

        self._in_chunks(range(len(worlds)), run, min_parallel=2)

    def _step(self, worlds, fn):
        def run(part):
            for d in part:
                fn(self.m, d)

        self._in_chunks(worlds, run, min_parallel=2 * self.threads)

    def _in_chunks(self, items, run, min_parallel: int):
        """``run(part)`` over ``items`` split into one part per thread (serially when fewer
        than ``min_parallel`` items or no pool)."""
        if self.pool is None or len(items) < min_parallel:
            run(items)
            return
        size = -(-len(items) // self.threads)
        list(self.pool.map(run, [items[i:i + size] for i in range(0, len(items), size)]))

    def _observe(self, d: mujoco.MjData) -> np.ndarray:
        return fresh_state(self.scene, self.scratch, d.qpos, d.qvel)
