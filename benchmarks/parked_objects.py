"""Would pruning PickPlaceCan's parked objects make the physics cheaper? Side by side, one run.

At reset the three other objects (milk, bread, cereal) sit on top of one another far from the
table. This prints how many of the contacts are theirs over the first physics steps, then
times 400 physics steps (one 16-action chunk) from the reset state with the scene as it is and
with the parked objects' collisions switched off, alternating, median of 6 each.

With ``--cases FILE`` (``diffsim-guide check-sim --states 100 --save-cases FILE``) it also
checks whether pruning leaves the rollouts unchanged: the C engine's deviation from
robosuite's recorded states over the first ``--states`` cases, as it is and pruned (the
parked objects' geoms colliding with nothing, their gravity compensated so that they hover).

    python benchmarks/parked_objects.py [--cases FILE --states 30]
"""

import argparse
import copy
import dataclasses
import time

import mujoco
import numpy as np

from eval.can_env import CanEnv

PARKED = ("Milk", "Bread", "Cereal")


def pruned_scene(scene):
    m = copy.copy(scene.model)
    ids = [m.body(f"{name}_main").id for name in PARKED]
    off = np.isin(m.geom_bodyid, ids)
    m.geom_contype[off] = 0
    m.geom_conaffinity[off] = 0
    m.body_gravcomp[ids] = 1.0
    return dataclasses.replace(scene, model=m)


def fidelity(path, states):
    from eval.fidelity import compare_cases, load_cases

    cases = load_cases(path)[:states]
    scenes = {}
    pruned = []
    for c in cases:
        key = id(c["scene"].model)
        if key not in scenes:
            scenes[key] = pruned_scene(c["scene"])
        pruned.append(dict(c, scene=scenes[key]))
    for name, cs in (("as it is", cases), ("parked objects pruned", pruned)):
        r = compare_cases(cs, "mujoco")
        print(f"C engine against robosuite, {r['states']} cases, {name}: within 1e-4 in {100 * r['fraction_within_1e-4']:.0f}%, "
              f"largest can deviation {r['max']['can_pos_m']:.1e} m / {r['max']['can_rot_rad']:.1e} rad")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--cases")
    p.add_argument("--states", type=int, default=30)
    args = p.parse_args()
    if args.cases:
        fidelity(args.cases, args.states)
    env = CanEnv()
    env.reset(3)
    e = env.env
    m = e.sim.model._model
    parked = [e.obj_body_id[n] for n in PARKED]
    pruned = copy.copy(m)
    off = np.isin(pruned.geom_bodyid, parked)
    pruned.geom_contype[off] = 0
    pruned.geom_conaffinity[off] = 0
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, e.sim.data._data)
    for k in range(400):
        mujoco.mj_step(m, d)
        if k in (0, 5, 50, 399):
            bodies = [(m.geom_bodyid[c.geom[0]], m.geom_bodyid[c.geom[1]]) for c in d.contact[:d.ncon]]
            theirs = sum(a in parked or b in parked for a, b in bodies)
            print(f"after physics step {k + 1:3d}: {d.ncon} contacts, {theirs} of them the parked objects'")
    times = {"as it is": [], "parked objects pruned": []}
    for _ in range(6):
        for name, model in (("as it is", m), ("parked objects pruned", pruned)):
            d = mujoco.MjData(model)
            mujoco.mj_copyData(d, model, e.sim.data._data)
            t = time.perf_counter()
            for _ in range(400):
                mujoco.mj_step(model, d)
            times[name].append(time.perf_counter() - t)
    a, b = (1e3 * np.median(v) for v in times.values())
    print(f"400 physics steps from the reset: {a:.1f} ms as it is, {b:.1f} ms pruned -> {a / b:.2f}x")


if __name__ == "__main__":
    main()
