"""The simulator backend on this CPU, side by side with robosuite's own env.step:

- one 16-step rollout of one world (engine) against robosuite's env.step over the same chunk;
- world-steps per second of the engine for batches of worlds;
- one central-difference gradient of a 16x7 chunk (96 perturbed entries, gripper skipped).

    python benchmarks/sim_rollout.py [--threads 2]
"""

import argparse
import time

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
    eng1 = MujocoEngine(scene, threads=1)
    eng1.rollout(start, actions[None])
    t = time.perf_counter()
    eng1.rollout(start, actions[None])
    t_one = time.perf_counter() - t
    print(f"16-step chunk, one world: robosuite env.step {1e3 * t_rs:.0f} ms, engine {1e3 * t_one:.0f} ms "
          f"-> {t_rs / t_one:.1f}x faster (target: at least 5x)")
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
