"""Differentiable rollout of a scene with MJX (MuJoCo XLA, JAX), and its adjoint: the gradient
of the rolled-out states w.r.t. the actions by reverse-mode automatic differentiation.

The same contract and substep loop as ``MujocoEngine``: per substep, MJX's position and velocity
stages (``mj_step1``), the OSC_POSE torques (ported from ``controller.py`` to JAX, differentiable
in the action), then actuation, acceleration, the constraint solver and the integrator
(``mj_step2``). The gripper's commands go through ``sign`` (their derivative is zero) and are
computed on the host, as in the other engines.

What it takes to differentiate the Can scene (``scripts/autodiff_survey`` measured each step):

- **The model.** MJX has no collision pair of a cylinder with a mesh or a box, and it compiles
  every pair of colliding meshes (the can's hull has 2,868 vertices, the first arm link's
  6,260). So the scene is rebuilt from its MJCF (``Scene.xml``) with convex hulls of at most
  ``maxhullvert`` vertices, the cylinders' and the arm's collisions off (``Scene.arm_bodies``:
  no object touches them), and, with ``contacts="objects"``, only the contacts of the task's
  objects (``Scene.object_bodies``: the can, with the fingers, the bins and the table). MuJoCo C
  replays robosuite's recorded controls on that model within 1.2e-4 of the original.
- **Two patches of MJX's solver**, applied to the ``mujoco.mjx`` module when the first engine is
  built (``_process_switches``, the one place this module changes process-wide state):
  its line search takes ``sqrt`` of the tangential force's squared norm, 0 on every padded
  contact row, whose derivative is infinite (every tangent turns NaN): ``safe_sqrt_in_solver``
  gives it a zero derivative at 0, with the same values. Its ``while_loop`` refuses reverse
  mode: ``scan_solver`` runs it as a scan of ``iterations`` steps (MJX's own line-search form),
  and the model's ``opt.iterations`` is set to the same (MuJoCo C at 8 replays as at 100).
  The patch is the process's: an engine asking for other ``iterations`` than the first's is
  refused, not silently run with the first's.
- **float64** (``jax_enable_x64``, set for the whole process by the same function: JAX arrays
  made after it default to float64).

Each action's substeps are rematerialized in the backward pass (``jax.checkpoint``), so the
adjoint keeps one state per action, not per substep. Compiled functions are cached on disk
(``cache_dir``); the first use of a scene compiles for minutes on a CPU.
"""

from __future__ import annotations

import copy
import os
from functools import partial
from pathlib import Path

import mujoco
import numpy as np

from diffsim_guide.sim.controller import ControllerParams, gripper_commands, scale_action
from diffsim_guide.sim.mujoco_engine import copy_data, model_hash, physics_model
from diffsim_guide.types import DirectControl, Scene, SetupError, SimState

try:  # optional: the engine is built only when asked for
    import jax
    import jax.numpy as jnp
    from mujoco import mjx
    from mujoco.mjx._src import forward as mjx_forward
    from mujoco.mjx._src import smooth as mjx_smooth
    from mujoco.mjx._src import solver as mjx_solver
    from mujoco.mjx._src import support as mjx_support
except ImportError as e:  # pragma: no cover - depends on the installation
    jax = None  # type: ignore[assignment]  # the engine refuses to build (_IMPORT_ERROR says why)
    _IMPORT_ERROR: ImportError | None = e
else:
    _IMPORT_ERROR = None


# -- MJX's solver, made differentiable ---------------------------------------------------------------

class _Proxy:
    """A module as one of MJX's modules sees it, with some of its attributes replaced."""

    def __init__(self, module, **replaced):
        self._module = module
        self.__dict__.update(replaced)

    def __getattr__(self, name):
        return getattr(self._module, name)  # the proxied module's own attribute


def safe_sqrt_in_solver() -> None:
    """MJX's solver module with ``jp.sqrt`` replaced by one of the same values whose derivative
    at 0 is 0 (not infinite). Its one array sqrt is the line search's tangential force norm,
    ``sqrt(|u + alpha v|^2)``, which is 0 on every padded or frictionless row."""
    def sqrt(x):
        zero = x == 0
        return jnp.where(zero, 0.0, jnp.sqrt(jnp.where(zero, 1.0, x)))

    mjx_solver.jp = _Proxy(jnp, sqrt=sqrt)


def scan_solver(iterations: int) -> None:
    """Make MJX's constraint solver run its loop as ``solver._while_loop_scan`` (a scan of
    ``iterations`` steps that turn to no-ops once converged, the form MJX's line search uses
    for reverse mode) instead of ``jax.lax.while_loop``, which reverse mode refuses. Only the
    solver's loop changes: every other while loop is left to JAX."""
    plain = jax.lax.while_loop

    def while_loop(cond, body, init):
        if getattr(body, "__qualname__", "").startswith("solve."):  # the solver's loop body, told by its name
            return mjx_solver._while_loop_scan(cond, body, init, iterations)
        return plain(cond, body, init)

    mjx_solver.jax = _Proxy(jax, lax=_Proxy(jax.lax, while_loop=while_loop))


_SOLVER_ITERATIONS: int | None = None  # the iterations the patched solver scans (the first engine's)


def _process_switches(iterations: int, cache_dir: str | None) -> None:
    """Everything process-wide the mjx engine sets, in one place: float64, JAX's compilation
    cache, and the two solver patches (once; a second engine must ask for the same iterations)."""
    global _SOLVER_ITERATIONS
    if _SOLVER_ITERATIONS is not None and _SOLVER_ITERATIONS != int(iterations):
        raise ValueError(f"the mjx engines of a process share MJX's patched solver, set to {_SOLVER_ITERATIONS} "
                         f"iterations by the first: got {iterations}; use one value per process")
    jax.config.update("jax_enable_x64", True)
    cache = os.environ.get("DIFFSIM_GUIDE_JAX_CACHE", str(Path.home() / ".cache/diffsim_guide/jax")) \
        if cache_dir is None else cache_dir
    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    if _SOLVER_ITERATIONS is None:
        safe_sqrt_in_solver()
        scan_solver(int(iterations))
        _SOLVER_ITERATIONS = int(iterations)


# -- the model MJX steps --------------------------------------------------------------------------

def mjx_model(scene: Scene, maxhullvert: int | None = 128, contacts: str = "objects", prune_parked: bool = True,
              iterations: int = 8) -> mujoco.MjModel:
    """The scene's model as MJX can step and differentiate it (see the module's docstring):
    rebuilt from ``scene.xml`` with hulls of at most ``maxhullvert`` vertices (None: the scene's
    own model), the collision switches of ``physics_model(scene, prune_parked)``, then the
    cylinders' and ``scene.arm_bodies``' collisions off and, with ``contacts="objects"``, only
    ``scene.object_bodies``' contacts kept; the solver capped at ``iterations``."""
    like = physics_model(scene, prune_parked)
    if maxhullvert is None:
        m = copy.copy(like)
    else:
        if not scene.xml:
            raise ValueError("maxhullvert rebuilds the model from the scene's MJCF, and this scene has none "
                             "(Scene.xml): pass maxhullvert=None")
        spec = mujoco.MjSpec.from_string(scene.xml)
        for mesh in spec.meshes:
            mesh.maxhullvert = int(maxhullvert)
        m = spec.compile()
        if (m.ngeom, m.nbody, m.nq, m.nv, m.nu) != (like.ngeom, like.nbody, like.nq, like.nv, like.nu):
            raise ValueError("the scene's MJCF compiles to another model than the scene's (sizes differ)")
        m.geom_contype[:], m.geom_conaffinity[:] = like.geom_contype, like.geom_conaffinity
        m.opt.disableflags, m.opt.enableflags = like.opt.disableflags, like.opt.enableflags
    off = (m.geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER) | np.isin(m.geom_bodyid, list(scene.arm_bodies))
    m.geom_contype[off] = m.geom_conaffinity[off] = 0
    if contacts == "objects":
        if not scene.object_bodies:
            raise ValueError("contacts='objects' keeps the contacts of the scene's objects, and it names none "
                             "(Scene.object_bodies): pass contacts='all'")
        obj = np.isin(m.geom_bodyid, list(scene.object_bodies)) & ~off
        m.geom_contype[:] = np.where(obj, 1, 0)
        m.geom_conaffinity[:] = np.where(m.geom_conaffinity > 0, 1, 0) | obj
    elif contacts != "all":
        raise ValueError(f"contacts must be 'objects' or 'all', got {contacts!r}")
    m.opt.iterations = int(iterations)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR  # nothing reads them; they feed nothing back
    return m


# -- the controllers, in JAX ----------------------------------------------------------------------

def _axisangle_to_mat(v):
    """[3] axis-angle -> [3, 3] (Rodrigues; robosuite's quat2mat(axisangle2quat(v)) up to its
    float32 rounding, which ``controller.quat_to_mat`` reproduces and a gradient does not need)."""
    angle2 = v @ v
    small = angle2 < 1e-24
    angle = jnp.sqrt(jnp.where(small, 1.0, angle2))
    k = v / angle
    K = jnp.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    R = jnp.eye(3) + jnp.sin(angle) * K + (1.0 - jnp.cos(angle)) * (K @ K)
    return jnp.where(small, jnp.eye(3), R)


def _goal_deltas(p: ControllerParams, arm_action):
    """``controller.goal_deltas`` for one action [6], in the world frame: (dpos [3], drot [3, 3])."""
    d = scale_action(p, arm_action, xp=jnp)
    Ro = jnp.asarray(p.origin_ori)
    return Ro @ d[:3], Ro @ _axisangle_to_mat(d[3:6]) @ Ro.T


def _osc_torques(m, p: ControllerParams, d, goal_pos, goal_ori, posture):
    """``controller.osc_torques`` for one world from MJX's step-1 quantities, clipped to the
    actuators' range (the uncoupled 3x3 blocks and the 6x6 are full rank: pinv is the inverse)."""
    site, site_body = int(p.eef_site), int(m.site_bodyid[p.eef_site])
    qv = np.asarray(p.qvel_idx)
    ref_pos, ref_ori = d.site_xpos[site], d.site_xmat[site].reshape(3, 3)
    jacp, jacr = mjx_support.jac(m, d, ref_pos, site_body)  # [nv, 3] each
    vel, wvel = jacp.T @ d.qvel, jacr.T @ d.qvel
    J = jnp.concatenate([jacp.T[:, qv], jacr.T[:, qv]])  # [6, 7]
    M = mjx_support.full_m(m, d)[qv][:, qv]
    q, qd, bias = d.qpos[np.asarray(p.qpos_idx)], d.qvel[qv], d.qfrc_bias[qv]
    kp, kd = jnp.asarray(p.kp), jnp.asarray(p.kd)
    force = (goal_pos - ref_pos) * kp[:3] - vel * kd[:3]
    err = 0.5 * jnp.cross(ref_ori.T, goal_ori.T).sum(0)  # 0.5 * sum_i cross(current[:, i], desired[:, i])
    torque = err * kp[3:] - wvel * kd[3:]
    Minv = jnp.linalg.inv(M)
    lam_inv = J @ Minv @ J.T
    lam_full = jnp.linalg.inv(lam_inv)
    if p.uncoupling:
        wrench = jnp.concatenate([jnp.linalg.solve(lam_inv[:3, :3], force), jnp.linalg.solve(lam_inv[3:, 3:], torque)])
    else:
        wrench = lam_full @ jnp.concatenate([force, torque])
    tau = J.T @ wrench + bias
    null = jnp.eye(7) - Minv @ J.T @ lam_full @ J
    kv = np.sqrt(p.nullspace_kp) * 2
    tau = tau + null.T @ (M @ (p.nullspace_kp * (posture - q) - kv * qd))
    return jnp.clip(tau, p.arm_ctrl_range[:, 0], p.arm_ctrl_range[:, 1])


# -- the engine -----------------------------------------------------------------------------------

_SHARED: dict[str, dict] = {}  # physics digest -> the MJX model and compiled functions of engines of it


def _pool(n: int) -> int:
    """Worlds are vmapped in batches of a power of two: each size compiles once."""
    return 1 << (max(1, n) - 1).bit_length()


class MjxEngine:
    """``rollout(starts, actions, t0, snapshots, postures)`` as ``MujocoEngine``'s, over MJX,
    and ``adjoint(starts, actions, postures)``: the rollout with its vector-Jacobian product
    (``SimDynamics`` backpropagates through it instead of estimating a Jacobian).

    Options: ``maxhullvert``, ``contacts``, ``prune_parked`` and ``iterations`` choose the model
    (``mjx_model``); ``cache_dir``: JAX's compilation cache (default
    ``~/.cache/diffsim_guide/jax``, or ``$DIFFSIM_GUIDE_JAX_CACHE``; '' for none). ``threads``:
    1 only (XLA spreads a batch over its own threads)."""

    one_batch = False
    has_adjoint = True
    threads = 1  # XLA's own threads step the batch

    def __init__(self, scene: Scene, maxhullvert: int | None = 128, contacts: str = "objects",
                 prune_parked: bool = True, iterations: int = 8, cache_dir: str | None = None, threads=None):
        if jax is None:
            raise SetupError(f"the mjx engine needs mujoco-mjx and JAX ({_IMPORT_ERROR}); "
                               "pip install -e '.[mjx]'")
        if threads not in (None, 1):
            raise ValueError(f"the mjx engine takes no host threads (got {threads}): XLA spreads a batch itself")
        if not isinstance(scene.controller, (ControllerParams, DirectControl)):
            raise ValueError(f"the mjx engine runs OSC_POSE or direct control, not {type(scene.controller).__name__}")
        _process_switches(iterations, cache_dir)
        self.scene, self.m = scene, scene.model
        self.physics = mjx_model(scene, maxhullvert, contacts, prune_parked, iterations) \
            if isinstance(scene.controller, ControllerParams) else self._direct_model(scene, iterations)
        self._key = self._controller_key(scene)
        # robosuite rebuilds an equal model at every reset: engines of equal physics share one MJX
        # model and its compiled functions (each compile holds gigabytes), which trace the first
        # such engine's constants; everything that differs between episodes is an input
        shared = _SHARED.setdefault(self._physics_key(), {})
        if not shared:
            shared.update(mx=mjx.put_model(self.physics), roll={}, adjoint={}, owner=self,
                          pullback=jax.jit(lambda fn, g: fn(g)[0]))
        self.mx, self._owner = shared["mx"], shared["owner"]
        self._roll = shared["roll"]  # (worlds, horizon) -> the compiled rollout
        self._adjoint = shared["adjoint"]  # horizon -> the compiled forward pass with its pullback
        self._pullback = shared["pullback"]

    def _physics_key(self) -> str:
        """A digest of everything the compiled functions hold as constants."""
        h = model_hash(self.physics)
        h.update(repr((self._key, self.scene.substeps, self.scene.observe, type(self.scene.controller).__name__)).encode())
        return h.hexdigest()

    @staticmethod
    def _direct_model(scene, iterations):
        m = copy.copy(scene.model)
        m.opt.iterations = int(iterations)
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
        return m

    @staticmethod
    def _controller_key(scene) -> tuple:
        """Everything of the controller that is compiled in (all but the posture)."""
        p = scene.controller
        return tuple((k, np.asarray(v).tobytes()) for k, v in sorted(vars(p).items()) if k != "initial_joint")

    def set_scene(self, scene: Scene):
        """Another episode of the same model: only the posture may change (it is an input)."""
        if scene.model is not self.scene.model:
            raise ValueError("set_scene keeps the model: build a new engine for another model")
        if self._controller_key(scene) != self._key:
            raise ValueError("the controller's parameters changed (other than its posture): build a new engine")
        self.scene = scene

    # -- one world, traced ------------------------------------------------------------------------
    def _posture(self):
        p = self.scene.controller
        return np.asarray(p.initial_joint, float) if isinstance(p, ControllerParams) else np.zeros(7)

    def _action_step(self, d, arm_action, grip_ctrl, posture):
        """One action (all substeps) of one world from Data d; returns the next Data."""
        m, p, n = self.mx, self.scene.controller, self.scene.substeps
        if isinstance(p, DirectControl):
            lo, hi = p.ctrl_range[:, 0], p.ctrl_range[:, 1]
            ctrl = d.ctrl.at[np.asarray(p.actuators)].set(lo + (jnp.clip(arm_action, -1.0, 1.0) + 1.0) / 2.0 * (hi - lo))
            d = d.replace(ctrl=ctrl)
            return jax.lax.fori_loop(0, n, lambda _, d_: mjx.step(m, d_), d)
        dpos, drot = _goal_deltas(p, arm_action[:6])
        integrate = {mujoco.mjtIntegrator.mjINT_EULER: mjx_forward.euler,
                     mujoco.mjtIntegrator.mjINT_IMPLICITFAST: mjx_forward.implicit}.get(int(self.physics.opt.integrator))
        if integrate is None:
            raise ValueError("the mjx engine splits each substep as mj_step1/mj_step2: Euler or implicitfast only")
        site = int(p.eef_site)

        def substep(carry, s):
            d, goal_pos, goal_ori = carry
            d = mjx_forward.fwd_velocity(m, mjx_forward.fwd_position(m, d))  # mj_step1
            first = s == 0  # the goal is set once per action, from the pose at its first substep
            goal_pos = jnp.where(first, d.site_xpos[site] + dpos, goal_pos)
            goal_ori = jnp.where(first, drot @ d.site_xmat[site].reshape(3, 3), goal_ori)
            ctrl = d.ctrl.at[np.asarray(p.arm_actuators)].set(_osc_torques(m, p, d, goal_pos, goal_ori, posture))
            d = d.replace(ctrl=ctrl.at[np.asarray(p.grip_actuators)].set(grip_ctrl))
            d = mjx_forward.fwd_acceleration(m, mjx_forward.fwd_actuation(m, d))  # mj_step2
            d = mjx_solver.solve(m, d) if d._impl.efc_J.size else d.replace(qacc=d.qacc_smooth)
            return (integrate(m, d), goal_pos, goal_ori), None

        init = (d, jnp.zeros(3), jnp.eye(3))
        return jax.lax.scan(substep, init, jnp.arange(n))[0][0]

    def _world(self, qpos0, qvel0, qacc0, actions, grip_ctrl, load, posture):
        """One world over H actions; it (re)starts from (qpos0, qvel0, qacc0) at the step where
        ``load`` is true. Returns (states [H, D], qpos, qvel, qacc_warmstart after each step)."""
        m = self.mx
        d0 = mjx.make_data(m).replace(qpos=qpos0, qvel=qvel0, qacc_warmstart=qacc0)
        step = jax.checkpoint(partial(self._action_step, posture=posture))  # rematerialized backward

        def one(d, inp):
            a, g, fresh = inp
            d = jax.tree_util.tree_map(lambda x0, x: jnp.where(fresh, x0, x), d0, d)
            d = step(d, a, g)
            k = mjx_smooth.kinematics(m, d)  # fresh kinematics of the end state, for the observer
            return d, (k.xpos, k.xquat, k.site_xpos, d.qpos, d.qvel, d.qacc_warmstart)

        _, (xpos, xquat, site_xpos, qpos, qvel, qacc) = jax.lax.scan(one, d0, (actions, grip_ctrl, load))
        states = self.scene.observe.batch(xpos, xquat, site_xpos, qpos, qvel, xp=jnp)
        return states, qpos, qvel, qacc

    # -- the host side ----------------------------------------------------------------------------
    def _inputs(self, starts, actions, t0):
        """The per-world numpy inputs: starts, the gripper's commands [N, H, 2], the load masks;
        and the gripper controller's accumulated action after each step (for snapshots)."""
        N, H, _ = actions.shape
        p = self.scene.controller
        if isinstance(p, ControllerParams):
            grip, after = gripper_commands(p, [s.controller_state for s in starts], actions[..., 6], t0)
            grip = np.clip(grip, p.grip_ctrl_range[:, 0], p.grip_ctrl_range[:, 1])
        else:
            grip = after = np.zeros((N, H, 0))
        load = np.arange(H)[None, :] == np.asarray(t0)[:, None]
        # MJX state fields by name
        qpos, qvel, qacc = (np.stack([getattr(s.data, k) for s in starts]) for k in ("qpos", "qvel", "qacc_warmstart"))
        return (qpos, qvel, qacc, grip, load), after

    def rollout(self, starts, actions: np.ndarray, t0=None, snapshots: bool = False, postures=None):
        """Roll N worlds: actions [N, H, A] -> states [N, H, D] after each action (see
        ``MujocoEngine.rollout``; entries before ``t0[i]`` are NaN). ``postures`` [N, 7]: each
        world's nullspace posture (default: this engine's scene's)."""
        N, H, _ = actions.shape
        starts = [starts] * N if isinstance(starts, SimState) else list(starts)
        t0 = np.zeros(N, int) if t0 is None else np.asarray(t0, int)
        postures = np.broadcast_to(self._posture() if postures is None else postures, (N, 7)).astype(float)
        cap = _pool(N)
        pad = lambda x: np.concatenate([x, np.repeat(x[-1:], cap - N, 0)]) if cap > N else x  # noqa: E731
        (qpos, qvel, qacc, grip, load), grip_cur = self._inputs(starts, actions, t0)
        args = [pad(x) for x in (qpos, qvel, qacc, np.asarray(actions, float), grip, load, postures)]
        key = (cap, H)
        if key not in self._roll:
            self._roll[key] = jax.jit(jax.vmap(self._owner._world))
        states, qpos, qvel, qacc = (np.array(x[:N]) for x in self._roll[key](*args))
        states[np.arange(H)[None, :] < t0[:, None]] = np.nan
        if not snapshots:
            return states
        snaps: list[SimState | None] = [None] * int(t0[0])
        for t in range(int(t0[0]), H):
            if t == t0[0]:
                snaps.append(starts[0])
                continue
            dd = copy_data(self.m, starts[0].data)
            dd.qpos[:], dd.qvel[:], dd.qacc_warmstart[:] = qpos[0, t - 1], qvel[0, t - 1], qacc[0, t - 1]
            snaps.append(SimState(dd, grip_cur[0, t - 1].copy()))
        return states, snaps

    def adjoint(self, starts, actions: np.ndarray, postures=None):
        """Actions [N, H, A] from one SimState each (or one for all) -> (states [N, H, D],
        pullback), where ``pullback(g [N, H, D])`` is g's vector-Jacobian product, the gradient
        [N, H, A] of sum(g * states) w.r.t. the actions (reverse mode through MJX, chunk by
        chunk: one forward pass and one backward pass each)."""
        N = actions.shape[0]
        starts = [starts] * N if isinstance(starts, SimState) else list(starts)
        postures = [None] * N if postures is None else list(postures)
        out = [self._adjoint_one(s, a, q) for s, a, q in zip(starts, actions, postures)]

        def pullback(g: np.ndarray) -> np.ndarray:
            return np.stack([pb(gi) for (_, pb), gi in zip(out, g)])

        return np.stack([x for x, _ in out]), pullback

    def _adjoint_one(self, start: SimState, actions: np.ndarray, posture=None):
        """One chunk: actions [H, A] -> (states [H, D], pullback [H, D] -> [H, A])."""
        H = actions.shape[0]
        qpos, qvel, qacc, grip, load = (x[0] for x in self._inputs([start], actions[None], np.zeros(1, int))[0])
        posture = self._posture() if posture is None else np.asarray(posture, float)
        if H not in self._adjoint:
            world = self._owner._world

            def forward(a, qpos, qvel, qacc, grip, load, posture):
                return jax.vjp(lambda a_: world(qpos, qvel, qacc, a_, grip, load, posture)[0], a)

            self._adjoint[H] = jax.jit(forward)
        states, fn = self._adjoint[H](np.asarray(actions, float), qpos, qvel, qacc, grip, load, posture)

        def pullback(g: np.ndarray) -> np.ndarray:
            return np.asarray(self._pullback(fn, jnp.asarray(g, jnp.float64)))

        return np.asarray(states), pullback
