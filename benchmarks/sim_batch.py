"""The simulator's guidance gradient amortized over a lockstep batch of episodes.

    python benchmarks/sim_batch.py [--engine warp] [--device cuda:0] [--batches 1 8 16 50] [--repeats 3]

B live episodes of the task (B environments, each reset with its own seed and stepped 40
random actions into the episode), one simulator backend through the public ``Dynamics``
API: ``start(env)`` per episode, then one differentiable ``rollout`` of B chunks (one per
episode) and its backward pass, the gradient every guided reverse step asks for. On the
Warp engine all B episodes share one engine and the finite differences of all B chunks run
in one batch of B x 193 worlds; on the C engine each episode's run on its own. Prints, per
B, the median time of one batched gradient and that time divided by B (the amortized cost
per episode), after one untimed call per B (the graph capture of that batch size).
``--previous`` (Warp engine) first times the same engine as it was before its batches grew by
1,024 worlds above 1,024 and its states came from the device's kinematics all at once: batches
of a power of two, each world's states observed on the host one at a time.
"""

import argparse
import time

import numpy as np
import torch

from diffsim_guide.dynamics import make_dynamics
from diffsim_guide.types import SimConfig
from eval.tasks import get_task


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="can")
    p.add_argument("--engine", default="mujoco", help="the simulator backend: mujoco or warp")
    p.add_argument("--device", help="the Warp device (cuda:0, cpu)")
    p.add_argument("--batches", type=int, nargs="+", default=[1, 8, 16, 50])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1, help="the C engine's threads")
    p.add_argument("--prune-parked", action=argparse.BooleanOptionalAction, default=None,
                   help="without the parked objects' collisions (default: the engine's)")
    p.add_argument("--previous", action="store_true",
                   help="Warp engine: also time it with power-of-two batches and the states observed on the host")
    args = p.parse_args()
    if args.previous and args.engine != "warp":
        p.error("--previous times the Warp engine's batches and observer: use it with --engine warp")
    task = get_task(args.task)
    sim = SimConfig(threads=args.threads, prune_parked=args.prune_parked, **({"device": args.device} if args.device else {}))
    dyn = make_dynamics(args.engine, task, sim=sim)
    rng = np.random.default_rng(0)
    envs = []
    for b in range(max(args.batches)):
        env = task.make_env()
        env.reset(task.eval_seed_base + b)
        for _ in range(40):
            env.step(rng.uniform(-1, 1, task.action_dim))
        dyn.begin_episode(env)
        envs.append(env)
    starts = [dyn.start(env) for env in envs]
    actions = torch.as_tensor(rng.uniform(-1, 1, (len(envs), 16, task.action_dim)), dtype=torch.float32)

    grads = {}

    def gradient(B: int, variant: str = "current") -> float:
        a = actions[:B].clone().requires_grad_(True)
        t = time.perf_counter()
        sig = dyn.rollout(starts[:B], a)
        (sig["can_tilt_deg"].sum() + sig["eef_height"].sum()).backward()
        elapsed = time.perf_counter() - t
        assert torch.isfinite(a.grad).all()
        grads.setdefault((B, variant), []).append(a.grad)
        return elapsed

    shared = len({id(s.engine) for s in starts}) == 1
    print(f"{task.name}, {args.engine} engine{' on ' + args.device if args.device else ''}: "
          f"{'one engine shared by all episodes' if shared else 'one engine per episode'}; "
          f"parked objects {'default' if args.prune_parked is None else ('pruned' if args.prune_parked else 'kept')}; "
          f"{args.repeats} repeats per batch, medians")
    engine = starts[0].engine
    variants = (["previous"] if args.previous else []) + ["current"]
    print(f"{'B':>4s} {'engine':>9s} {'worlds':>7s} {'one batched gradient s':>23s} {'per episode s':>14s}")
    for B in args.batches:
        for v in variants:
            if args.previous:
                engine.pool_granule = 1 << 40 if v == "previous" else 1024
                engine.observe_on_host = v == "previous"
            gradient(B, v)  # untimed: allocates and captures this batch size
            t = float(np.median([gradient(B, v) for _ in range(args.repeats)]))
            worlds = getattr(engine, "n", 0) if args.engine == "warp" else B * 193
            print(f"{B:4d} {v:>9s} {worlds:7d} {t:23.3f} {t / B:14.4f}", flush=True)
    # run to run: the same gradient again (atomic accumulation and contact order may differ)
    for (B, v), gs in grads.items():
        spread = max(float((g - gs[0]).abs().max()) for g in gs[1:]) / float(gs[0].abs().max())
        alone = grads.get((1, v))
        first = max(float((g[0] - alone[0][0]).abs().max()) for g in gs) / float(alone[0][0].abs().max()) \
            if alone else float("nan")
        print(f"B={B}{' ' + v if args.previous else ''}: {len(gs)} runs of the same gradient differ by at most "
              f"{spread:.2e} of its largest entry; episode 0's row differs from its gradient alone (B=1) by at most "
              f"{first:.2e}")


if __name__ == "__main__":
    main()
