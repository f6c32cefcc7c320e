"""MJX's gradient by automatic differentiation against MuJoCo C's central differences, case by
case (issue 21's third column, on the survey's cases).

    python scripts/autodiff_survey/mjx_gradients.py runs/survey --maxhullvert 128 --robot-contacts-off \
        --x64 --safe-sqrt --solver-scan 8 [--cases 10] [--substeps 25]

Per case, two objectives of the state after the first N substeps of the recorded controls: the
can's height and its R_zz (the cosine of its tilt, what `G(can_rzz > cos(5deg))` reads), and
their gradients with respect to those N substeps' controls [N, nu]:
- MJX in reverse mode (both solver patches of ``mjx_case.py``; one compile, then per case);
- MuJoCo C's central differences on the same model and solver iterations, at steps 1e-6, 1e-4
  and 1e-2 (2 x N x nu rollouts each).
Printed per pair: cosine, sign agreement (entries above 1% of the larger gradient's largest),
norm ratio; and the directional check: MuJoCo C's objective one step of 1e-3 along each
gradient's unit direction minus one step against it (positive: the gradient points uphill).
The case's phase: free (no finger touches the can), grasp (one does, the can not yet 1 cm up),
transport (lifted). Runs in the project's environment with the ``[mjx]`` extra.
"""

import argparse
import time
from pathlib import Path

import mujoco
import numpy as np
from common import attempt, c_rollout, case_start
from mjx_case import mjx_rollout, prepared_model, scene_options

STEPS = (1e-6, 1e-4, 1e-2)
CHECK = 1e-3


def c_objectives(m, d, case, ctrl, can):
    """MuJoCo C from the case's start under ctrl: (the can's height, its R_zz) at the end."""
    q = c_rollout(m, d, case, ctrl).qpos
    w, x, y, _ = q[can + 3:can + 7]
    return np.array([q[can + 2], 1 - 2 * (x * x + y * y)])


def c_central(m, d, case, ctrl, can, h):
    """Both objectives' gradients [2, N, nu] by MuJoCo C's central differences at step h."""
    g = np.zeros((2, ctrl.size))
    flat = ctrl.ravel()
    for k in range(flat.size):
        e = np.zeros_like(flat)
        e[k] = h
        g[:, k] = (c_objectives(m, d, case, (flat + e).reshape(ctrl.shape), can)
                   - c_objectives(m, d, case, (flat - e).reshape(ctrl.shape), can)) / (2 * h)
    return g.reshape(2, *ctrl.shape)


def phase(m, case, can_body, lifted_z=0.870):
    """free / grasp / transport at the case's start: transport once the can is 1 cm above its
    resting height (0.860 m on the table), else grasp where a finger touches it, else free."""
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = case["qpos0"], case["qvel0"]
    mujoco.mj_forward(m, d)
    touch = any(
        {m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]} & {can_body}
        and any(m.body(m.geom_bodyid[g]).name.startswith("gripper0") for g in (c.geom1, c.geom2))
        for c in d.contact[:d.ncon])
    lifted = d.xpos[can_body][2] > lifted_z
    return "transport" if lifted else ("grasp" if touch else "free")


def compare(a, b):
    """(cosine, sign agreement, norm of b / norm of a); (1, 1, 1) where both are exactly zero
    (the can untouched over the substeps: no control moves it)."""
    if not a.any() and not b.any():
        return 1.0, 1.0, 1.0
    cos = float(a.ravel() @ b.ravel() / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-300))
    big = np.maximum(np.abs(a), np.abs(b)) > 0.01 * max(np.abs(a).max(), np.abs(b).max())
    sign = float((np.sign(a[big]) == np.sign(b[big])).mean()) if big.any() else float("nan")
    return cos, sign, float(np.linalg.norm(b) / max(np.linalg.norm(a), 1e-300))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    scene_options(p)
    args = p.parse_args()
    if not (args.safe_sqrt and args.solver_scan):
        p.error("MJX's reverse-mode gradient needs --safe-sqrt and --solver-scan N (mjx_case.py says why)")
    import jax

    jax.config.update("jax_enable_x64", args.x64)
    import jax.numpy as jnp
    from mujoco import mjx

    cases = np.load(Path(args.folder) / "cases.npz")
    m = prepared_model(args, cases)
    ok, mx = attempt("put_model", lambda: mjx.put_model(m))
    if not ok:
        return
    can = m.joint("Can_joint0").qposadr[0]
    can_body = m.body("Can_main").id
    dtype = jnp.float64 if args.x64 else jnp.float32

    def objectives(ctrl, q0, v0, a0):
        q = mjx_rollout(mx, q0, v0, a0, ctrl)[-1]
        _, x, y, _ = q[can + 3:can + 7]
        return jnp.stack([q[can + 2], 1 - 2 * (x * x + y * y)])

    jac = jax.jit(jax.jacrev(objectives))
    d = mujoco.MjData(m)
    names = ("height", "R_zz")
    print(f"{'case':>4s} {'phase':>9s} {'objective':>9s} {'estimator':>10s} {'cosine':>7s} {'signs':>6s} "
          f"{'norm/autodiff':>13s} {'check':>10s}")
    for i in range(min(args.cases, len(cases["seed"]))):
        case = case_start(cases, i)
        ctrl = cases["ctrl"][i][:args.substeps]
        t = time.perf_counter()
        ok, g = attempt("gradient (reverse mode)", lambda: np.asarray(jac(*(jnp.asarray(x, dtype) for x in (
            ctrl, case["qpos0"], case["qvel0"], case["qacc0"])))))
        if not ok:
            return
        t_ad = time.perf_counter() - t
        t = time.perf_counter()
        fds = {h: c_central(m, d, case, ctrl, can, h) for h in STEPS}
        t_fd = (time.perf_counter() - t) / len(STEPS)
        ph = phase(m, case, can_body)
        for j, name in enumerate(names):
            for est, grad in [("autodiff", g[j])] + [(f"FD {h:g}", fd[j]) for h, fd in fds.items()]:
                u = grad / max(np.linalg.norm(grad), 1e-300)
                check = (c_objectives(m, d, case, ctrl + CHECK * u, can)[j]
                         - c_objectives(m, d, case, ctrl - CHECK * u, can)[j])
                cos, sign, ratio = compare(g[j], grad) if est != "autodiff" else (1.0, 1.0, 1.0)
                finite = ("" if np.isfinite(grad).all() else " (not finite)") + ("" if grad.any() else " (zero)")
                print(f"{i:4d} {ph:>9s} {name:>9s} {est:>10s} {cos:7.3f} {sign:6.2f} {ratio:13.3g} {check:+10.2e}{finite}")
        print(f"case {i} (seed {int(cases['seed'][i])}, step {int(cases['t'][i])}): MJX gradient {t_ad:.1f} s"
              f"{' (with compile)' if i == 0 else ''}, MuJoCo C central differences {t_fd:.1f} s per step size",
              flush=True)


if __name__ == "__main__":
    main()
