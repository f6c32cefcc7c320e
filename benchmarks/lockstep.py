"""The main table with and without lockstep, against its env.step floor, in one run.

    python benchmarks/lockstep.py [--episodes 50] [--workers 2] [--lockstep 25] [--out DIR]

Runs the default evaluation (base, rank-learned, guided-learned on the task's fixed seeds)
twice through ``eval.runner.run_evaluation``: one episode per job, then ``--lockstep B``
episodes per job. For each run it prints the wall time (process start, environments, episodes
and all), the env.step floor (the sum of the episodes' ``env_step_s`` divided by the
workers: what the evaluation costs if everything but robosuite's own steps were free) and
their ratio. Then the two tables side by side, and per seed what lockstep changed: the first
chunk's largest action difference, and the seeds whose success or violation differ (contact
amplifies the batch's rounding; the table must stay within the intervals).

The runs are written under ``--out`` (default: a temporary folder, removed afterwards).
"""

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from eval.cli import eval_config
from eval.report import summarize
from eval.runner import run_evaluation

METHODS = ["base", "rank-learned", "guided-learned"]


def run(task, config, seeds, out: Path, workers: int, lockstep: int) -> tuple[float, list[dict]]:
    t = time.perf_counter()
    eps = run_evaluation(task, config, METHODS, seeds, out, workers=workers, lockstep=lockstep)
    return time.perf_counter() - t, eps


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="can")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--lockstep", type=int, default=25)
    p.add_argument("--out", help="keep the two runs here (OUT/unbatched, OUT/lockstep-B)")
    args = p.parse_args()
    task, config = eval_config(["--task", args.task])  # what 'diffsim-guide eval' runs
    seeds = [task.eval_seed_base + i for i in range(args.episodes)]
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="lockstep-bench-"))
    runs = {}
    try:
        for name, b in (("unbatched", 1), (f"lockstep-{args.lockstep}", args.lockstep)):
            out = root / name
            if out.exists():
                raise SystemExit(f"{out} exists: a timing needs a fresh run (remove it, or choose another --out)")
            runs[name] = (b, *run(task, config, seeds, out, args.workers, b))
    finally:
        if not args.out:
            shutil.rmtree(root, ignore_errors=True)

    print(f"{task.name}: {len(METHODS)} methods x {args.episodes} episodes, {args.workers} workers, "
          f"policy {config.policy}, world model {config.wm}")
    print(f"{'run':16s} {'wall s':>8s} {'env.step floor s':>17s} {'wall / floor':>12s} {'episodes':>9s}")
    for name, (b, wall, eps) in runs.items():
        floor = sum(e["env_step_s"] for e in eps) / args.workers
        print(f"{name:16s} {wall:8.1f} {floor:17.1f} {wall / floor:12.2f} {len(eps):9d}")
    (_, w1, e1), (_, w2, e2) = runs.values()
    print(f"lockstep / unbatched wall time: {w2 / w1:.2f}")

    s1, s2 = summarize(e1, task, config.spec), summarize(e2, task, config.spec)
    key = lambda es: {(e["method"], e["seed"]): e for e in es}  # noqa: E731
    k1, k2 = key(e1), key(e2)
    print("\nmethod            run        success % [95% CI]     violation % [95% CI]    "
          "first-chunk max |da|   seeds differing (success, violation)")
    for m in METHODS:
        pairs = [(k1[m, s], k2[m, s]) for s in seeds if (m, s) in k1 and (m, s) in k2]
        da = max(float(np.max(np.abs(np.array(a["first_actions"]) - np.array(b["first_actions"])))) for a, b in pairs)
        ds = [a["seed"] for a, b in pairs if a["success"] != b["success"]]
        dv = [a["seed"] for a, b in pairs if a["violation"] != b["violation"]]
        for name, s, extra in (("unbatched", s1[m], ""), ("lockstep", s2[m], f"{da:.1e}   {len(ds)}, {len(dv)}")):
            print(f"{m:17s} {name:10s} {100 * s['success']:5.1f} {_ci(s['success_ci'])}   "
                  f"{100 * s['violation']:5.1f} {_ci(s['violation_ci'])}   {extra}")
        if ds or dv:
            print(f"{'':17s} seeds: success differs {ds}, violation differs {dv}")


def _ci(ci) -> str:
    return f"[{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]".ljust(10)


if __name__ == "__main__":
    main()
