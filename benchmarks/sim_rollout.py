"""The simulator backend on this CPU, side by side with robosuite's own env.step:

- one 16-step rollout of one world (engine, compiled and numpy controllers) against robosuite's
  env.step over the same chunk, and the physics alone (400 x mj_step1 + mj_step2), the floor
  for any engine of this scene;
- world-steps per second of the engine for batches of worlds;
- one central-difference gradient of a 16x7 chunk (96 perturbed entries, gripper skipped).

    python benchmarks/sim_rollout.py [--threads 2]
"""

import argparse
import time

import mujoco
import numpy as np

from diffsim_guide.sim.gradients import jacobian_fd, jacobian_smooth
from diffsim_guide.sim.mujoco_engine import MujocoEngine
from eval.can_env import CanEnv
from eval.scene import export_scene, sim_start


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    env = CanEnv()
    env.reset(0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        env.step(rng.uniform(-1, 1, 7))
    scene, start, saved = export_scene(env), sim_start(env), env.get_state()
    actions = rng.uniform(-1, 1, (16, 7))
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    t_rs = time.perf_counter() - t
    env.set_state(saved)
    d = mujoco.MjData(scene.model)
    mujoco.mj_copyData(d, scene.model, start.data)
    t = time.perf_counter()
    for _ in range(16 * scene.substeps):
        mujoco.mj_step1(scene.model, d)
        mujoco.mj_step2(scene.model, d)
    t_phys = time.perf_counter() - t
    times = {}
    for compiled in (False, True):
        eng1 = MujocoEngine(scene, threads=1, compiled=compiled)
        eng1.rollout(start, actions[None])  # warm-up (and the compile, if not cached)
        t = time.perf_counter()
        eng1.rollout(start, actions[None])
        times[compiled] = time.perf_counter() - t
    t_one = times[True]
    print(f"16-step chunk, one world: robosuite env.step {1e3 * t_rs:.0f} ms; engine, compiled controller "
          f"{1e3 * t_one:.0f} ms -> {t_rs / t_one:.1f}x faster (target: at least 5x); numpy controller "
          f"{1e3 * times[False]:.0f} ms -> {t_rs / times[False]:.1f}x")
    print(f"physics alone ({16 * scene.substeps} x mj_step1 + mj_step2): {1e3 * t_phys:.0f} ms, so no engine of this "
          f"scene can be more than {t_rs / t_phys:.1f}x faster than env.step on this machine")
    eng = MujocoEngine(scene, threads=args.threads)
    for n in (1, 16, 64, 193):
        t = time.perf_counter()
        eng.rollout(start, np.repeat(actions[None], n, 0))
        dt = time.perf_counter() - t
        print(f"{n:4d} worlds x 16 steps x {scene.substeps} substeps: {dt:6.2f} s, {n * 16 * scene.substeps / dt:9.0f} world-steps/s ({args.threads} threads)")
    t = time.perf_counter()
    jacobian_fd(eng, start, actions)
    t_fd = time.perf_counter() - t
    t = time.perf_counter()
    jacobian_smooth(eng, start, actions, samples=32)
    t_sm = time.perf_counter() - t
    print(f"central-difference gradient, 16x7 chunk (96 entries, re-simulating from each perturbed step): {t_fd:.2f} s (target: at most 3 s)")
    print(f"Gaussian-smoothing gradient, 32 antithetic pairs: {t_sm:.2f} s")
    print(f"robosuite env.step for the same 2*96 perturbed chunks, full length, would take about {2 * 96 * t_rs:.1f} s")


if __name__ == "__main__":
    main()
