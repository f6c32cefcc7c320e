"""MJX (MuJoCo XLA, JAX on the CPU) on the survey's cases: does it load the Can scene, replay
the recorded controls as MuJoCo C does, give a finite gradient, and at what cost.

    python scripts/autodiff_survey/mjx_case.py runs/survey [--cases 5] [--x64]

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


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("folder")
    p.add_argument("--cases", type=int, default=5)
    p.add_argument("--x64", action="store_true", help="JAX in float64 (default float32)")
    p.add_argument("--keep-pedestal", action="store_true",
                   help="keep the mount pedestal's collisions (MJX has no cylinder-mesh or cylinder-box pair)")
    args = p.parse_args()
    import jax

    jax.config.update("jax_enable_x64", args.x64)
    import jax.numpy as jnp
    from mujoco import mjx

    folder = Path(args.folder)
    m = mujoco.MjModel.from_binary_path(str(folder / "can.mjb"))
    cases = np.load(folder / "cases.npz")
    if not args.keep_pedestal:
        print(f"switched off the collisions of the cylinders of {drop_cylinders(m)}")
        c_dev = c_replay(m, cases, args.cases)
        print(f"MuJoCo C on the model without it, the recorded controls: largest qpos deviation {c_dev:.1e}")
    print(f"jax {jax.__version__}, mujoco {mujoco.__version__}, devices {jax.devices()}, x64={args.x64}")
    print(f"model: nq {m.nq} nv {m.nv} ngeom {m.ngeom} solver {m.opt.solver} cone {m.opt.cone} integrator {m.opt.integrator}")
    ok, mx = attempt("put_model", lambda: mjx.put_model(m))
    if not ok:
        return
    print("put_model: loaded")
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
        q0, v0, ctrl, ref = (jnp.asarray(cases[k][i], dtype) for k in ("qpos0", "qvel0", "ctrl", "qpos"))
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

    grad = jax.jit(jax.grad(objective))
    q0, v0, ctrl = (jnp.asarray(cases[k][0], dtype) for k in ("qpos0", "qvel0", "ctrl"))
    t = time.perf_counter()
    ok, g = attempt("gradient", lambda: np.asarray(grad(ctrl, q0, v0)))
    if not ok:
        return
    t1 = time.perf_counter() - t
    t = time.perf_counter()
    g = np.asarray(grad(ctrl, q0, v0))
    t2 = time.perf_counter() - t
    print(f"gradient of the can's final height w.r.t. {ctrl.shape} controls: finite {bool(np.isfinite(g).all())}, "
          f"norm {float(np.linalg.norm(g)):.3e}; first call {t1:.1f} s (compile), then {t2:.2f} s per gradient")


if __name__ == "__main__":
    main()
