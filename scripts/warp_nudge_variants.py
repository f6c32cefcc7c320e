"""Does an engine option remove the Warp engine's growth of rounding-sized differences?

    python scripts/warp_nudge_variants.py [--episodes 3 6 7] [--device cpu]

The episodes of ``benchmarks/warp_determinism.py`` (the task's evaluation seeds, each stepped 40
random actions, then one random 16-action chunk; the same random draws), each rolled by a fresh
Warp engine from its start and from the start with every velocity nudged by 1e-6, under each
variant: the default; the constraint solver run to its iteration cap; multi-contact CCD off; 4x the CCD iterations at 1/100 the CCD tolerance;
the parked objects' collisions pruned. Prints the largest state difference and the first
action step above 1e-5 per episode. (MuJoCo C, float64, keeps the same nudge below 1.1e-5 on
all these episodes: ``warp_determinism.py``'s "C engine, nudged" column.)
"""

import argparse
import copy
import dataclasses

import mujoco
import numpy as np

from diffsim_guide.sim.warp_engine import WarpEngine
from eval.tasks import get_task

VARIANTS = {
    "default": {},
    "solver to its 100 iterations (tolerance 0)": {"tolerance_zero": True},
    "multi-contact CCD off": {"no_multiccd": True},
    "CCD iterations x4, tolerance / 100": {"ccd": True},
    "parked objects pruned": {"prune_parked": True},
}


def nudged(state, model, by: float):
    data = mujoco.MjData(model)
    mujoco.mj_copyData(data, model, state.data)
    data.qvel[:] += by
    return dataclasses.replace(state, data=data)


def engine(scene, device, variant: dict) -> WarpEngine:
    if variant.get("no_multiccd"):
        scene = dataclasses.replace(scene, model=copy.copy(scene.model))
        scene.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MULTICCD)
    eng = WarpEngine(scene, device=device, prune_parked=variant.get("prune_parked", False))
    if variant.get("tolerance_zero"):
        eng.mw.opt.tolerance.fill_(0.0)
    if variant.get("ccd"):
        eng.mw.opt.ccd_iterations = eng.mw.opt.ccd_iterations * 4
        eng.mw.opt.ccd_tolerance.fill_(float(eng.mw.opt.ccd_tolerance.numpy()[0]) / 100)
    return eng


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, nargs="+", default=[3, 6, 7])
    p.add_argument("--device", default="cpu")
    p.add_argument("--nudge", type=float, default=1e-6)
    args = p.parse_args()
    task = get_task("can")
    n = max(args.episodes) + 1
    if n > 8:
        p.error("--episodes are 0 to 7 (warp_determinism.py's default eight)")
    rng = np.random.default_rng(0)  # the draws of warp_determinism.py with its default 8 episodes
    envs = []
    for b in range(8):
        env = task.make_env()
        env.reset(task.eval_seed_base + b)
        for _ in range(40):
            env.step(rng.uniform(-1, 1, task.action_dim))
        envs.append(env)
    actions = rng.uniform(-1, 1, (8, 16, task.action_dim))
    for name, variant in VARIANTS.items():
        cells = []
        for i in args.episodes:
            scene, start = envs[i].scene(), envs[i].get_state()
            eng = engine(scene, args.device, variant)
            a = eng.rollout(start, actions[i:i + 1])[0]
            b = eng.rollout(nudged(start, scene.model, args.nudge), actions[i:i + 1])[0]
            d = np.abs(a - b).max(-1)
            first = int(np.argmax(d > 1e-5)) if (d > 1e-5).any() else None
            cells.append(f"episode {i}: {d.max():.2e} (from step {first})")
        print(f"{name:44s} " + "; ".join(cells), flush=True)


if __name__ == "__main__":
    main()
