"""MJX (MuJoCo XLA, JAX on the CPU) on the survey's cases: does it load the Can scene, replay
the recorded controls as MuJoCo C does, give a finite gradient, and at what cost.

    python scripts/autodiff_survey/mjx_case.py runs/survey [--cases 5] [--x64] [--maxhullvert 32] [--robot-contacts-off]
        [--safe-sqrt] [--solver-scan N] [--locate-nan]

A gradient needs both patches of MJX's solver: ``--safe-sqrt`` (else NaN, forward and reverse
mode alike; ``--locate-nan`` finds where) and ``--solver-scan`` (reverse mode refuses the
solver's while loop). ``mjx_gradients.py`` compares the gradients with MuJoCo C's.

Runs in the project's environment with the ``[mjx]`` extra (the survey's numbers were measured
in an environment of its own, JAX 0.10.2; the extra's JAX 0.6.2 replays the cases the same).
The solver's two patches are the mjx engine's (``diffsim_guide.sim.mjx_engine``). Prints one
line per measurement, or the error that stopped it.
"""

import argparse
import time
from pathlib import Path

import mujoco
import numpy as np
from common import attempt, c_replay, c_rollout, case_start, drop_cylinders

from diffsim_guide.sim.mjx_engine import safe_sqrt_in_solver, scan_solver


def quat_angle(a, b):
    d = np.abs(np.sum(a * b, -1)).clip(0, 1)
    return 2 * np.arccos(d)


def c_final_height(m: mujoco.MjModel, cases, ctrl: np.ndarray, can: int) -> float:
    """Case 0's start replayed by MuJoCo C with these controls: the can's final height."""
    return float(c_rollout(m, mujoco.MjData(m), case_start(cases, 0), ctrl).qpos[can + 2])


def hull_model(folder: Path, like: mujoco.MjModel, maxhullvert: int) -> mujoco.MjModel:
    """The scene compiled from robosuite's XML with every mesh's convex hull capped, and the
    exported model's collision switches (the parked objects off)."""
    spec = mujoco.MjSpec.from_file(str(folder / "can.xml"))
    for mesh in spec.meshes:
        mesh.maxhullvert = maxhullvert
    m = spec.compile()
    if m.ngeom != like.ngeom:
        raise ValueError(f"can.xml compiles to {m.ngeom} geoms, can.mjb has {like.ngeom}")
    m.geom_contype[:], m.geom_conaffinity[:] = like.geom_contype, like.geom_conaffinity
    m.opt.disableflags, m.opt.enableflags = like.opt.disableflags, like.opt.enableflags
    return m


def locate_nan(mx, cases, dtype):
    """Which of one mjx.step's outputs have a non-finite tangent, along a direction in the
    controls and one in the state (qpos, qvel). A step computes the kinematics, contacts and
    constraint rows of its start state, then the solver's accelerations, then integrates: the
    first stage whose fields turn non-finite is where the derivative breaks."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    q0, v0 = (jnp.asarray(cases[k][0], dtype) for k in ("qpos0", "qvel0"))
    c0 = jnp.asarray(cases["ctrl"][0][0], dtype)
    d0 = mjx.make_data(mx).replace(qpos=q0, qvel=v0, ctrl=c0)
    d0 = jax.jit(mjx.forward)(mx, d0)  # a consistent start (warm start, kinematics)
    rng = np.random.default_rng(1)
    unit = lambda n: jnp.asarray(rng.normal(size=n) / np.sqrt(n), dtype)  # noqa: E731

    def step(q, v, c):
        return mjx.step(mx, d0.replace(qpos=q, qvel=v, ctrl=c))

    along = {"the controls": (jnp.zeros_like(q0), jnp.zeros_like(v0), unit(c0.size)),
             "the state": (unit(q0.size) * 1e-3, unit(v0.size), jnp.zeros_like(c0))}
    jvp = jax.jit(lambda t: jax.jvp(step, (q0, v0, c0), t))
    for name, tangent in along.items():
        t = time.perf_counter()
        primal, tan = jvp(tangent)
        bad, fine = [], 0
        for path, leaf in jax.tree_util.tree_flatten_with_path(tan)[0]:
            leaf = np.asarray(leaf)
            if not np.issubdtype(leaf.dtype, np.floating) or leaf.size == 0:
                continue
            n = int((~np.isfinite(leaf)).sum())
            if n:
                bad.append(f"{jax.tree_util.keystr(path)} ({n} of {leaf.size})")
            else:
                fine += 1
        ncon = int(np.asarray(primal._impl.ncon)) if hasattr(primal._impl, "ncon") else -1
        print(f"one step along {name} ({time.perf_counter() - t:.0f} s{', with compile' if name == 'the controls' else ''}): "
              f"{fine} fields with finite tangents; not finite: {', '.join(bad) or 'none'}; contacts {ncon}", flush=True)


def mjx_rollout(mx, qpos0, qvel0, qacc0, ctrl):
    """MJX from (qpos0, qvel0; the solver warm-started from qacc0 where given) under the controls
    ctrl [substeps, nu]: qpos after every substep [substeps, nq]."""
    import jax
    from mujoco import mjx

    d = mjx.make_data(mx).replace(qpos=qpos0, qvel=qvel0)
    if qacc0 is not None:
        d = d.replace(qacc_warmstart=qacc0)

    def step(d, c):
        d = mjx.step(mx, d.replace(ctrl=c))
        return d, d.qpos

    return jax.lax.scan(step, d, ctrl)[1]


def scene_options(p: argparse.ArgumentParser):
    """The options that prepare the scene and MJX's solver (``prepared_model``)."""
    p.add_argument("folder")
    p.add_argument("--cases", type=int, default=5)
    p.add_argument("--x64", action="store_true", help="JAX in float64 (default float32)")
    p.add_argument("--keep-pedestal", action="store_true",
                   help="keep the mount pedestal's collisions (MJX has no cylinder-mesh or cylinder-box pair)")
    p.add_argument("--maxhullvert", type=int,
                   help="rebuild the scene from can.xml with every mesh's convex hull at most this many vertices "
                        "(the can's has 2868 vertices and the first arm link's 6260: MJX compiles every mesh pair)")
    p.add_argument("--robot-contacts-off", action="store_true",
                   help="switch off the arm links' and the mount's collisions (the fingers, the can, the bins stay)")
    p.add_argument("--can-contacts-only", action="store_true",
                   help="keep only the contacts of the can with everything else (no finger-bin, no bin-table)")
    p.add_argument("--substeps", type=int, help="replay only each case's first N substeps (default: all 400)")
    p.add_argument("--safe-sqrt", action="store_true",
                   help="the solver's line search takes the tangential force's norm as sqrt with a zero "
                        "derivative at zero (the same values; MJX's math.norm does the same): d sqrt(0) is "
                        "infinite, and the padded contacts' zero rows turn the whole tangent into NaN")
    p.add_argument("--solver-scan", type=int, metavar="N",
                   help="run the constraint solver's loop as a scan of N iterations (MJX's own line-search "
                        "form), so that reverse mode goes through it; MuJoCo C then runs N iterations too")


def prepared_model(args, cases) -> mujoco.MjModel:
    """The survey's scene with ``scene_options``' changes, each reported with MuJoCo C's replay
    of the recorded controls on the changed model; MJX's solver patched as they ask."""
    folder = Path(args.folder)
    m = mujoco.MjModel.from_binary_path(str(folder / "can.mjb"))
    if args.maxhullvert:
        m = hull_model(folder, m, args.maxhullvert)
        print(f"rebuilt from can.xml with convex hulls of at most {args.maxhullvert} vertices")
    if args.robot_contacts_off:
        off = [g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name.startswith(("robot0_link", "fixed_mount0"))]
        m.geom_contype[off] = m.geom_conaffinity[off] = 0
        print(f"switched off the collisions of {len(off)} arm and mount geoms")
    if args.can_contacts_only:
        can = np.isin(m.geom_bodyid, [m.body("Can_main").id])
        m.geom_contype[:] = np.where(can, 1, 0)
        m.geom_conaffinity[:] = np.where(m.geom_conaffinity > 0, 1, 0) | can
        print(f"only the can's {int(can.sum())} geoms collide with the others")
    if args.maxhullvert or args.robot_contacts_off or args.can_contacts_only:
        print(f"MuJoCo C on the changed model, the recorded controls: largest qpos deviation "
              f"{c_replay(m, cases, args.cases):.1e}")
    if not args.keep_pedestal:
        print(f"switched off the collisions of the cylinders of {drop_cylinders(m)}")
        c_dev = c_replay(m, cases, args.cases)
        print(f"MuJoCo C on the model without it, the recorded controls: largest qpos deviation {c_dev:.1e}")
    if args.safe_sqrt:
        safe_sqrt_in_solver()
        print("the solver's line search with a sqrt whose derivative at 0 is 0")
    if args.solver_scan:
        scan_solver(args.solver_scan)
        m.opt.iterations = args.solver_scan
        print(f"the solver as a scan of {args.solver_scan} iterations (MuJoCo C too: opt.iterations = "
              f"{args.solver_scan}); MuJoCo C on it, the recorded controls: largest qpos deviation "
              f"{c_replay(m, cases, args.cases):.1e}")
    return m


def main():
    p = argparse.ArgumentParser(description=__doc__)
    scene_options(p)
    p.add_argument("--step-only", action="store_true", help="time the compile of one mjx.step, then stop")
    p.add_argument("--locate-nan", action="store_true",
                   help="forward mode through one mjx.step from case 0's start, along the controls and along "
                        "the state: list the fields of Data whose tangent is not finite, then stop")
    args = p.parse_args()
    import jax

    jax.config.update("jax_enable_x64", args.x64)
    import jax.numpy as jnp
    from mujoco import mjx

    cases = np.load(Path(args.folder) / "cases.npz")
    m = prepared_model(args, cases)
    print(f"jax {jax.__version__}, mujoco {mujoco.__version__}, devices {jax.devices()}, x64={args.x64}")
    print(f"model: nq {m.nq} nv {m.nv} ngeom {m.ngeom} solver {m.opt.solver} cone {m.opt.cone} integrator {m.opt.integrator}")
    ok, mx = attempt("put_model", lambda: mjx.put_model(m))
    if not ok:
        return
    print(f"put_model: loaded; {mjx.make_data(mx)._impl.contact.dist.shape[0]} contact slots", flush=True)
    if args.step_only:
        t = time.perf_counter()
        ok, _ = attempt("step compile", lambda: jax.jit(mjx.step).lower(mx, mjx.make_data(mx)).compile())
        print(f"one mjx.step compiled in {time.perf_counter() - t:.0f} s" if ok else "", flush=True)
        return
    if args.locate_nan:
        locate_nan(mx, cases, jnp.float64 if args.x64 else jnp.float32)
        return
    can = m.joint("Can_joint0").qposadr[0]
    arm = [m.joint(f"robot0_joint{i}").qposadr[0] for i in range(1, 8)]

    def rollout(qpos0, qvel0, ctrl):
        return mjx_rollout(mx, qpos0, qvel0, None, ctrl)

    roll = jax.jit(rollout)
    dtype = jnp.float64 if args.x64 else jnp.float32
    worst = {"arm_rad": 0.0, "can_pos_m": 0.0, "can_rot_rad": 0.0}
    for i in range(min(args.cases, len(cases["seed"]))):
        q0, v0, ctrl, ref = (jnp.asarray(cases[k][i][:args.substeps] if k in ("ctrl", "qpos") else cases[k][i], dtype)
                             for k in ("qpos0", "qvel0", "ctrl", "qpos"))
        t = time.perf_counter()
        ok, qs = attempt("rollout", lambda: np.asarray(roll(q0, v0, ctrl)))
        if not ok:
            return
        el = time.perf_counter() - t
        ref = np.asarray(ref)
        worst["arm_rad"] = max(worst["arm_rad"], float(np.abs(qs[:, arm] - ref[:, arm]).max()))
        worst["can_pos_m"] = max(worst["can_pos_m"], float(np.abs(qs[:, can:can + 3] - ref[:, can:can + 3]).max()))
        worst["can_rot_rad"] = max(worst["can_rot_rad"], float(quat_angle(qs[:, can + 3:can + 7], ref[:, can + 3:can + 7]).max()))
        print(f"case {i} (seed {int(cases['seed'][i])}, step {int(cases['t'][i])}): {len(ctrl)} substeps in {el:.2f} s"
              f"{' (with compile)' if i == 0 else ''}; largest deviation so far {worst}")

    def objective(ctrl, q0, v0):
        qs = rollout(q0, v0, ctrl)
        return qs[-1, can + 2]

    q0, v0, ctrl = (jnp.asarray(cases[k][0][:args.substeps] if k == "ctrl" else cases[k][0], dtype)
                    for k in ("qpos0", "qvel0", "ctrl"))
    rng = np.random.default_rng(0)
    dirs = [rng.normal(size=ctrl.shape) for _ in range(2)]
    dirs = [u / np.linalg.norm(u) for u in dirs]
    grad = jax.jit(jax.grad(objective))
    t = time.perf_counter()
    ok, g = attempt("gradient (reverse mode)", lambda: np.asarray(grad(ctrl, q0, v0)))
    if ok:
        t1 = time.perf_counter() - t
        t = time.perf_counter()
        g = np.asarray(grad(ctrl, q0, v0))
        print(f"gradient of the can's final height w.r.t. {ctrl.shape} controls: finite {bool(np.isfinite(g).all())}, "
              f"norm {float(np.linalg.norm(g)):.3e}; first call {t1:.1f} s (compile), then "
              f"{time.perf_counter() - t:.2f} s per gradient")
        derivs = [float(g.ravel() @ u.ravel()) for u in dirs]
    else:  # forward mode goes through the solver's while loop: directional derivatives
        jvp = jax.jit(lambda c, u: jax.jvp(lambda c_: objective(c_, q0, v0), (c,), (u,))[1])
        derivs = []
        for k, u in enumerate(dirs):
            t = time.perf_counter()
            ok, d = attempt("directional derivative (forward mode)", lambda: float(jvp(ctrl, jnp.asarray(u, dtype))))
            if not ok:
                return
            derivs.append(d)
            print(f"forward-mode directional derivative {k} of the can's final height w.r.t. {ctrl.shape} controls: "
                  f"{d:+.4e}, finite {np.isfinite(d)}, {time.perf_counter() - t:.1f} s{' (with compile)' if k == 0 else ''}")
    # the same derivatives by central differences through MuJoCo C (float64) on the same model
    for h in (1e-6, 1e-4, 1e-2):
        for k, u in enumerate(dirs):
            fd = (c_final_height(m, cases, np.asarray(ctrl) + h * u, can)
                  - c_final_height(m, cases, np.asarray(ctrl) - h * u, can)) / (2 * h)
            print(f"direction {k}: MuJoCo C central difference at step {h:g}: {fd:+.4e}; MJX {derivs[k]:+.4e}")


if __name__ == "__main__":
    main()
