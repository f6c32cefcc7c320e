"""Compile the Warp engine's GPU kernels ahead of time, on a machine without a GPU.

    python scripts/warp_aot.py [--arch 90] [--task can]      # then pack ~/.cache/warp (DEVELOPERS.md)

MuJoCo Warp builds its kernels for the model it is given, so the modules to compile are those
one rollout of the task's scene loads: this runs one on Warp's CPU device (with and without the
parked objects' collisions), then compiles every loaded module for the CUDA architecture
``--arch`` (90: the H100 and H200) with Warp's own NVRTC into Warp's kernel cache, where a GPU
process of the same Warp and MuJoCo Warp versions finds them instead of compiling (the first
GPU use otherwise compiles for about 9 minutes). Modules of functions only have nothing to
compile and are listed as skipped. On this project's 2-core machine: 65 modules in about 20
minutes.
"""

import argparse
import time

import numpy as np


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="can")
    p.add_argument("--arch", type=int, default=90, help="the CUDA compute capability times ten (default 90)")
    args = p.parse_args()

    import warp as wp
    from warp._src import context

    from diffsim_guide.sim.warp_engine import WarpEngine
    from eval.tasks import get_task

    task = get_task(args.task)
    env = task.make_env()
    env.reset(task.eval_seed_base)
    for prune in (False, True):  # the two physics models --sim-prune-parked chooses between
        engine = WarpEngine(env.scene(), device="cpu", prune_parked=prune)
        engine.rollout([env.get_state()] * 2, np.zeros((2, 1, task.action_dim)))
    modules = list(context.user_modules.values())
    t0, done, skipped = time.time(), 0, []
    for i, module in enumerate(modules):
        t = time.time()
        try:
            wp.compile_aot_module(module, arch=args.arch)
        except RuntimeError as e:
            if "No compilable kernels" not in str(e):
                raise
            skipped.append(module.name)
            continue
        done += 1
        print(f"[{i + 1}/{len(modules)}] {module.name}: {time.time() - t:.1f} s", flush=True)
    print(f"{done} modules compiled for sm_{args.arch} in {time.time() - t0:.0f} s "
          f"({len(skipped)} without kernels skipped); cache: {wp.config.kernel_cache_dir}")


if __name__ == "__main__":
    main()
