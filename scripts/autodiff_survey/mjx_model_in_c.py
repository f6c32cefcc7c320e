"""Where the mjx engine's deviations from robosuite come from: MuJoCo C stepping the model MJX
steps (``mjx_model``), and that model with each of its changes undone, on the cases of a
``check-sim --engine mjx`` run; beside MJX's own deviations from that run.

    diffsim-guide check-sim --engine mjx --states 50 --save-cases runs/mjx/cases50.pkl.xz --json runs/mjx/check50.json
    python scripts/autodiff_survey/mjx_model_in_c.py runs/mjx/cases50.pkl.xz runs/mjx/check50.json

If MuJoCo C on MJX's model follows robosuite where MJX does not, the difference is MJX's own
(its collision routines and solver), not the model's changes.
"""

import argparse
import dataclasses
import json

import numpy as np

from diffsim_guide.sim.mjx_engine import mjx_model
from diffsim_guide.sim.mujoco_engine import MujocoEngine
from eval.fidelity import load_cases
from eval.tasks.can import TASK

VARIANTS = {
    "MJX's model (hulls of 128, arm off, the can's contacts only, 8 iterations)": {},
    "with 100 solver iterations": {"iterations": 100},
    "with the scene's own meshes": {"maxhullvert": None},
    "with every contact but the arm's": {"contacts": "all"},
}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("cases", help="cases saved by check-sim --save-cases")
    p.add_argument("check", help="the JSON of check-sim --engine mjx on those cases")
    args = p.parse_args()
    mjx_dev = {(s["seed"], s["t"]): s for s in json.load(open(args.check))["per_state"]}
    rows = []
    for c in load_cases(args.cases):
        out = {}
        for name, kw in VARIANTS.items():
            scene = dataclasses.replace(c["scene"], model=mjx_model(c["scene"], **kw), parked_bodies=())
            sim = MujocoEngine(scene, threads=1).rollout(c["start"], c["actions"][None])[0]
            d = TASK.pose_deviation(c["robosuite"], sim)
            out[name] = (float(d["can_pos_m"].max()), float(d["eef_pos_m"].max()))
        s = mjx_dev[(c["seed"], c["t"])]
        rows.append({"seed": c["seed"], "t": c["t"], "mjx": (s["can_pos_m"], s["eef_pos_m"]), **out})
    rows.sort(key=lambda r: -r["mjx"][0])
    print("largest can / end-effector position deviation from robosuite over 16 actions (m)\n")
    print("| seed, step | MJX | " + " | ".join(f"MuJoCo C, {n}" for n in VARIANTS) + " |")
    print("|---" * (2 + len(VARIANTS)) + "|")
    for r in rows[:12]:
        print(f"| {r['seed']}, {r['t']} | " + " | ".join("%.1e / %.1e" % r[k] for k in ["mjx", *VARIANTS]) + " |")
    print(f"\nover all {len(rows)} states (can position):")
    for k in ["mjx", *VARIANTS]:
        a = np.array([r[k][0] for r in rows])
        print(f"- {'MJX' if k == 'mjx' else 'MuJoCo C, ' + k}: median {np.median(a):.1e} m, largest {a.max():.1e} m, "
              f"{int((a < 1e-3).sum())} of {len(a)} within 1e-3 m")


if __name__ == "__main__":
    main()
