"""The cost of one video frame of a task's scene on this machine, beside the env.step it
illustrates: offscreen rendering from the task's camera (``eval.render.Camera``) at the clips'
size and at twice it, and one environment step, interleaved from the same live state.

    python benchmarks/render_frame.py [--task can] [--frames 40]

``eval --video`` takes one frame every ``--video-every`` steps (4 by default), so a clip costs
about frame / (4 x env.step) of the episode's simulation on top of it.
"""

import argparse
import os
import time

from eval import render
from eval.tasks.gl import choose_backend


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="can")
    p.add_argument("--frames", type=int, default=40)
    args = p.parse_args()
    gl = choose_backend()  # before MuJoCo is imported
    import numpy as np

    from eval.tasks import get_task

    task = get_task(args.task)
    env = task.make_env()
    env.reset(task.eval_seed_base)
    model, data = env.model_data()
    sizes = [(render.WIDTH, render.HEIGHT), (2 * render.WIDTH, 2 * render.HEIGHT)]
    cameras = [render.Camera(model, task.camera, w, h) for w, h in sizes]
    for c in cameras:
        c(data)  # the first frame sets up the context
    times = {s: [] for s in [*sizes, "env.step"]}
    rng = np.random.default_rng(0)
    for _ in range(args.frames):
        for size, cam in zip(sizes, cameras):
            t = time.perf_counter()
            cam(data)
            times[size].append(time.perf_counter() - t)
        t = time.perf_counter()
        env.step(rng.uniform(-0.3, 0.3, task.action_dim))
        times["env.step"].append(time.perf_counter() - t)
    for c in cameras:
        c.close()
    step = np.median(times["env.step"]) * 1e3
    print(f"{task.name}, camera {task.camera}, MUJOCO_GL={gl}, {os.cpu_count()} CPUs, {args.frames} frames each (medians)")
    for (w, h) in sizes:
        ms = np.median(times[(w, h)]) * 1e3
        print(f"  frame {w}x{h}: {ms:.1f} ms  ({ms / step:.1f}x an env.step)")
    print(f"  env.step: {step:.1f} ms")


if __name__ == "__main__":
    main()
