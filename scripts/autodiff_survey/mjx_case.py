"""MJX (MuJoCo XLA, JAX on the CPU) on the survey's cases: does it load the Can scene, replay
the recorded controls as MuJoCo C does, give a finite gradient, and at what cost.

    python scripts/autodiff_survey/mjx_case.py runs/survey [--cases 5] [--x64] [--maxhullvert 32] [--robot-contacts-off]

Runs in its own environment (mujoco==3.9.0 mujoco-mjx==3.9.0, which bring JAX): the pinned
stack does not hold JAX. Prints one line per measurement, or the error that stopped it.
"""

import argparse
import time
from pathlib import Path

import mujoco
import numpy as np
from common import attempt, c_replay, drop_cylinders


def quat_angle(a, b):
    d = np.abs(np.sum(a * b, -1)).clip(0, 1)
    return 2 * np.arccos(d)


def c_final_height(m: mujoco.MjModel, cases, ctrl: np.ndarray, can: int) -> float:
    """Case 0's start replayed by MuJoCo C with these controls: the can's final height."""
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.qacc_warmstart[:] = cases["qpos0"][0], cases["qvel0"][0], cases["qacc0"][0]
    for c in ctrl:
        d.ctrl[:] = c
        mujoco.mj_step(m, d)
    return float(d.qpos[can + 2])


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


def main():
    p = argparse.ArgumentParser(description=__doc__)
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
    p.add_argument("--step-only", action="store_true", help="time the compile of one mjx.step, then stop")
    p.add_argument("--substeps", type=int, help="replay only each case's first N substeps (default: all 400)")
    args = p.parse_args()
    import jax

    jax.config.update("jax_enable_x64", args.x64)
    import jax.numpy as jnp
    from mujoco import mjx

    folder = Path(args.folder)
    m = mujoco.MjModel.from_binary_path(str(folder / "can.mjb"))
    cases = np.load(folder / "cases.npz")
    if args.maxhullvert:
        m = hull_model(folder, m, args.maxhullvert)
        print(f"rebuilt from can.xml with convex hulls of at most {args.maxhullvert} vertices")
    if args.robot_contacts_off:
        off = [g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name.startswith(("robot0_link", "fixed_mount0"))]
        m.geom_contype[off] = m.geom_conaffinity[off] = 0
        print(f"switched off the collisions of {len(off)} arm and mount geoms")
    if args.maxhullvert or args.robot_contacts_off:
        print(f"MuJoCo C on the changed model, the recorded controls: largest qpos deviation "
              f"{c_replay(m, cases, args.cases):.1e}")
    if not args.keep_pedestal:
        print(f"switched off the collisions of the cylinders of {drop_cylinders(m)}")
        c_dev = c_replay(m, cases, args.cases)
        print(f"MuJoCo C on the model without it, the recorded controls: largest qpos deviation {c_dev:.1e}")
    print(f"jax {jax.__version__}, mujoco {mujoco.__version__}, devices {jax.devices()}, x64={args.x64}")
    print(f"model: nq {m.nq} nv {m.nv} ngeom {m.ngeom} solver {m.opt.solver} cone {m.opt.cone} integrator {m.opt.integrator}")
    ok, mx = attempt("put_model", lambda: mjx.put_model(m))
    if not ok:
        return
    print("put_model: loaded", flush=True)
    if args.step_only:
        t = time.perf_counter()
        ok, _ = attempt("step compile", lambda: jax.jit(mjx.step).lower(mx, mjx.make_data(mx)).compile())
        print(f"one mjx.step compiled in {time.perf_counter() - t:.0f} s" if ok else "", flush=True)
        return
    can = m.joint("Can_joint0").qposadr[0]
    arm = [m.joint(f"robot0_joint{i}").qposadr[0] for i in range(1, 8)]

    def rollout(qpos0, qvel0, ctrl):
        d = mjx.make_data(mx).replace(qpos=qpos0, qvel=qvel0)

        def step(d, c):
            d = mjx.step(mx, d.replace(ctrl=c))
            return d, d.qpos

        _, qs = jax.lax.scan(step, d, ctrl)
        return qs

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
