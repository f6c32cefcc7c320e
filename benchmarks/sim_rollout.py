"""The simulator backend on this CPU, side by side with robosuite's own env.step:

- one 16-step rollout of one world (engine, compiled and numpy controllers) against robosuite's
  env.step over the same chunk, and the physics alone (400 x mj_step1 + mj_step2), the floor
  for any engine of this scene;
- world-steps per second of the engine for batches of worlds;
- one central-difference gradient of a 16x7 chunk (96 perturbed entries, gripper skipped).

    python benchmarks/sim_rollout.py [--threads 2] [--repeats 9]
"""

import argparse
import time

import mujoco
import numpy as np

from diffsim_guide.sim.gradients import jacobian_fd, jacobian_smooth
from diffsim_guide.sim.mujoco_engine import MujocoEngine
from eval.tasks.can import TASK


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=9, help="interleaved repeats of the one-world timings")
    args = p.parse_args()
    env = TASK.make_env()
    env.reset(0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        env.step(rng.uniform(-1, 1, 7))
    scene, start = env.scene(), env.get_state()
    saved = start
    actions = rng.uniform(-1, 1, (16, 7))
    engines = {compiled: MujocoEngine(scene, threads=1, compiled=compiled) for compiled in (True, False)}
    for eng1 in engines.values():
        eng1.rollout(start, actions[None])  # warm-up (and the compile, if not cached)
    d = mujoco.MjData(scene.model)

    def robosuite():
        for a in actions:
            env.step(a)

    def physics():
        mujoco.mj_copyData(d, scene.model, start.data)
        for _ in range(16 * scene.substeps):
            mujoco.mj_step1(scene.model, d)
            mujoco.mj_step2(scene.model, d)

    # interleaved repeats, medians: single timings on this shared machine vary by 15% or more
    runs = {"robosuite": robosuite, "physics": physics, "compiled": lambda: engines[True].rollout(start, actions[None]),
            "numpy": lambda: engines[False].rollout(start, actions[None])}
    times = {k: [] for k in runs}
    for _ in range(args.repeats):
        env.set_state(saved)  # robosuite's chunk starts where the engines' does (not timed)
        for k, fn in runs.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    t_rs, t_phys, t_one, t_np = (float(np.median(times[k])) for k in ("robosuite", "physics", "compiled", "numpy"))
    env.set_state(saved)
    print(f"16-step chunk, one world, median of {args.repeats} interleaved runs: robosuite env.step {1e3 * t_rs:.0f} ms; "
          f"engine, compiled controller {1e3 * t_one:.1f} ms -> {t_rs / t_one:.1f}x faster (target: at least 5x); "
          f"numpy controller {1e3 * t_np:.0f} ms -> {t_rs / t_np:.1f}x")
    print(f"physics alone, called from Python ({16 * scene.substeps} x mj_step1 + mj_step2, no controller): "
          f"{1e3 * t_phys:.1f} ms ({t_rs / t_phys:.1f}x faster than env.step; the engine calls MuJoCo from compiled code)")
    eng = MujocoEngine(scene, threads=args.threads)
    for n in (1, 16, 64, 193):
        t = time.perf_counter()
        eng.rollout(start, np.repeat(actions[None], n, 0))
        dt = time.perf_counter() - t
        print(f"{n:4d} worlds x 16 steps x {scene.substeps} substeps: {dt:6.2f} s, {n * 16 * scene.substeps / dt:9.0f} world-steps/s ({args.threads} threads)")
    t = time.perf_counter()
    jacobian_fd(eng, start, actions, frozen=TASK.frozen_action_dims)
    t_fd = time.perf_counter() - t
    t = time.perf_counter()
    jacobian_smooth(eng, start, actions, samples=32, frozen=TASK.frozen_action_dims)
    t_sm = time.perf_counter() - t
    print(f"central-difference gradient, 16x7 chunk (96 entries, re-simulating from each perturbed step): {t_fd:.2f} s (target: at most 3 s)")
    print(f"Gaussian-smoothing gradient, 32 antithetic pairs: {t_sm:.2f} s")
    print(f"robosuite env.step for the same 2*96 perturbed chunks, full length, would take about {2 * 96 * t_rs:.1f} s")


if __name__ == "__main__":
    main()
