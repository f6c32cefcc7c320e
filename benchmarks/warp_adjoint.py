"""The Warp engine's adjoint (MuJoCo Warp's differentiable build) on the Can scene, side by side
in one run with the MuJoCo C engine's central differences:

- per gradient of a 16x7 chunk (a forward pass on the tape and one backward pass) at B = 1 and
  B = 8 worlds, amortized per world, with its split into the taped forward and the backward,
  and the Warp engine's plain rollout of the same batch (what the tape adds);
- the memory the tape holds over one chunk (the process's resident set before and after);
- ``--check``: the build's inertia adjoint, with and without ``single_cinert_adjoint``, against
  central differences (the gradient of a weighted sum of the mass matrix and of the bias forces
  w.r.t. qpos, from one live state).

    python benchmarks/warp_adjoint.py [--device cpu] [--batches 1 8] [--repeats 2] [--check]
"""

import argparse
import resource
import time

import numpy as np

from diffsim_guide.sim.gradients import jacobian_fd
from diffsim_guide.sim.mujoco_engine import MujocoEngine
from diffsim_guide.sim.warp_engine import WarpEngine, differentiable
from eval.tasks.can import TASK


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def check_inertia(engine, start) -> None:
    """The mass matrix's and the bias forces' gradient w.r.t. qpos: the build as it is, with the
    inertia fix, and central differences."""
    import contextlib

    import mujoco_warp as mjw
    import warp as wp

    from diffsim_guide.sim.warp_adjoint import single_cinert_adjoint

    @wp.kernel
    def weighted(x: wp.array2d(dtype=float), w: wp.array(dtype=float), loss: wp.array(dtype=float)):
        i = wp.tid()
        wp.atomic_add(loss, 0, x[0, i] * w[i])

    q0 = np.asarray(start.data.qpos, np.float32)
    for field in ("M", "qfrc_bias"):
        n = engine.m.nM if field == "M" else engine.m.nv
        w = wp.array(np.random.default_rng(0).normal(size=n).astype(np.float32), dtype=float)

        def loss(q, grad, fix):
            d = mjw.put_data(engine.physics, start.data, nworld=1, nconmax=64, njmax=256)
            if grad:
                mjw.enable_grad(d)
            d.qpos = wp.array(q[None], dtype=float, requires_grad=grad)
            out = wp.zeros(1, dtype=float, requires_grad=grad)
            tape = wp.Tape()
            with tape, (single_cinert_adjoint() if fix else contextlib.nullcontext()):
                mjw.step1(engine.mw, d)
                wp.launch(weighted, dim=n, inputs=[getattr(d, field), w], outputs=[out])
            if not grad:
                return float(out.numpy()[0])
            tape.backward(loss=out)
            return d.qpos.grad.numpy()[0, :7].astype(np.float64)

        E = np.eye(len(q0), dtype=np.float32) * 1e-3
        fd = np.array([(loss(q0 + E[i], False, True) - loss(q0 - E[i], False, True)) / 2e-3 for i in range(7)])
        for fix in (False, True):
            ad = loss(q0, True, fix)
            cos = ad @ fd / np.linalg.norm(ad) / np.linalg.norm(fd)
            print(f"d(w . {field})/d qpos (arm joints), {'with' if fix else 'without'} the inertia fix: cosine {cos:.5f} "
                  f"to central differences, norm ratio {np.linalg.norm(ad) / np.linalg.norm(fd):.3f}")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--device", default="cpu", help="Warp device (cpu, cuda:0)")
    p.add_argument("--batches", type=int, nargs="+", default=[1, 8])
    p.add_argument("--repeats", type=int, default=2, help="timed repeats after a warm-up (the first use compiles)")
    p.add_argument("--check", action="store_true", help="also the inertia adjoint against central differences")
    args = p.parse_args()
    if not differentiable():
        raise SystemExit("needs MuJoCo Warp's differentiable build: pip install -e '.[warp-diff]'")
    env = TASK.make_env()
    env.reset(0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        env.step(rng.uniform(-1, 1, 7))
    scene, start = env.scene(), env.get_state()
    actions = rng.uniform(-1, 1, (16, 7))
    warp = WarpEngine(scene, device=args.device)
    c = MujocoEngine(scene, threads=2)
    if args.check:
        check_inertia(warp, start)
    jacobian_fd(c, start, actions, frozen=TASK.frozen_action_dims)  # warm-up
    t = time.perf_counter()
    for _ in range(args.repeats):
        jacobian_fd(c, start, actions, frozen=TASK.frozen_action_dims)
    t_fd = (time.perf_counter() - t) / args.repeats
    print(f"MuJoCo C, central differences (96 entries, 2 threads): {t_fd:.2f} s per gradient")
    for B in args.batches:
        a = np.repeat(actions[None], B, 0)
        states, pullback = warp.adjoint(start, a)  # warm-up: compiles, allocates the batch's worlds
        pullback(np.ones_like(states))
        rss0 = _rss_mb()
        fwd = bwd = plain = 0.0
        for _ in range(args.repeats):
            t = time.perf_counter()
            states, pullback = warp.adjoint(start, a)
            fwd += time.perf_counter() - t
            peak = _rss_mb()
            t = time.perf_counter()
            pullback(np.ones_like(states))
            bwd += time.perf_counter() - t
            t = time.perf_counter()
            warp.rollout(start, a)
            plain += time.perf_counter() - t
            del pullback
        fwd, bwd, plain = fwd / args.repeats, bwd / args.repeats, plain / args.repeats
        print(f"Warp adjoint on {args.device}, B = {B}: {fwd + bwd:.2f} s per batch (taped forward {fwd:.2f} s, "
              f"backward {bwd:.2f} s) = {(fwd + bwd) / B:.2f} s per gradient, {(fwd + bwd) / B / t_fd:.2f}x the C engine's "
              f"central differences; plain rollout of the batch {plain:.2f} s; the tape holds about "
              f"{peak - rss0:.0f} MB (resident set)")


if __name__ == "__main__":
    main()
