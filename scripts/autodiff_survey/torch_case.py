"""mujoco-torch (a PyTorch port of MJX, with a differentiable mode of smoothed contacts) on
the survey's cases: load, replay the recorded controls, gradient, cost.

    python scripts/autodiff_survey/torch_case.py runs/survey [--cases 3] [--smooth]

Runs in its own environment (``pip install mujoco-torch==0.2.0`` brings MuJoCo 4.1 and its own
torch, beside neither of the pinned ones). MuJoCo 4.1 cannot read the 3.9 binary model, so the
scene is compiled from robosuite's XML (``can.xml``: the parked objects stay switched on).
"""

import argparse
import time
from pathlib import Path

import mujoco
import numpy as np
import torch
from common import attempt, c_replay, drop_cylinders


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("folder")
    p.add_argument("--cases", type=int, default=3)
    p.add_argument("--smooth", action="store_true", help="mujoco_torch.differentiable_mode() for the gradient")
    args = p.parse_args()
    import mujoco_torch as mt

    folder = Path(args.folder)
    cases = np.load(folder / "cases.npz")
    print(f"mujoco-torch, mujoco {mujoco.__version__}, torch {torch.__version__}")
    ok, m = attempt("compiling the scene", lambda: mujoco.MjModel.from_xml_string((folder / "can.xml").read_text()))
    if not ok:
        return
    print(f"model: nq {m.nq} nv {m.nv} ngeom {m.ngeom} solver {m.opt.solver}")
    print(f"switched off the collisions of the cylinders of {drop_cylinders(m)}; MuJoCo C then replays the "
          f"recorded controls within {c_replay(m, cases, args.cases):.1e} (qpos)")
    ok, mx = attempt("device_put(model)", lambda: mt.device_put(m, dtype=torch.float64))
    if not ok:
        return
    print("device_put(model): loaded")
    can = m.joint("Can_joint0").qposadr[0]
    arm = [m.joint(f"robot0_joint{i}").qposadr[0] for i in range(1, 8)]

    def rollout(i, ctrl):
        d0 = mujoco.MjData(m)
        d0.qpos[:], d0.qvel[:] = cases["qpos0"][i], cases["qvel0"][i]
        d = mt.device_put(d0, dtype=torch.float64)
        qs = []
        for c in ctrl:
            d = mt.step(mx, d.replace(ctrl=c))
            qs.append(d.qpos)
        return torch.stack(qs)

    worst = {"arm_rad": 0.0, "can_pos_m": 0.0}
    for i in range(min(args.cases, len(cases["seed"]))):
        ctrl = torch.as_tensor(cases["ctrl"][i], dtype=torch.float64)
        t = time.perf_counter()
        with torch.no_grad():
            ok, qs = attempt("rollout", lambda: rollout(i, ctrl).numpy())
        if not ok:
            return
        el = time.perf_counter() - t
        ref = cases["qpos"][i]
        worst["arm_rad"] = max(worst["arm_rad"], float(np.abs(qs[:, arm] - ref[:, arm]).max()))
        worst["can_pos_m"] = max(worst["can_pos_m"], float(np.abs(qs[:, can:can + 3] - ref[:, can:can + 3]).max()))
        print(f"case {i}: {len(ctrl)} substeps in {el:.1f} s; largest deviation so far {worst}", flush=True)
    ctrl = torch.as_tensor(cases["ctrl"][0], dtype=torch.float64).requires_grad_(True)
    t = time.perf_counter()
    with mt.differentiable_mode() if args.smooth else torch.enable_grad():
        ok, _ = attempt("gradient", lambda: rollout(0, ctrl)[-1, can + 2].backward())
    if not ok:
        return
    g = ctrl.grad.numpy()
    print(f"gradient of the can's final height w.r.t. {tuple(ctrl.shape)} controls{' (differentiable mode)' if args.smooth else ''}: "
          f"finite {bool(np.isfinite(g).all())}, norm {float(np.linalg.norm(g)):.3e}, {time.perf_counter() - t:.1f} s")


if __name__ == "__main__":
    main()
