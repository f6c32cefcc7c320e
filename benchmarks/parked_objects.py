"""What pruning PickPlaceCan's parked objects buys, and whether it changes the rollouts. Side by
side, one run. The engines prune them by default (``mujoco_engine.physics_model``).

At reset the three other objects (milk, bread, cereal) sit on top of one another far from the
table. This prints how many of the contacts are theirs over the first physics steps, then
times 400 physics steps (one 16-action chunk) from the reset state with the scene as it is and
with the parked objects switched off, alternating, median of 6 each.

With ``--cases FILE`` (``diffsim-guide check-sim --states 100 --save-cases FILE``) it does the
same from the live states the engine starts from, over the first ``--states`` cases: how many
of their contacts are the parked objects' (they fall from their perch onto the floor, which is
an infinite plane, and rest there), the C engine's 16-step rollouts timed as it is and pruned
(alternating, median of 7), and whether pruning leaves the rollouts unchanged: the engine's
deviation from robosuite's recorded states, as it is and pruned (the parked objects' geoms
colliding with nothing).

    python benchmarks/parked_objects.py [--cases FILE --states 30]
"""

import argparse
import time

import mujoco
import numpy as np

from diffsim_guide.sim.mujoco_engine import MujocoEngine, copy_data, physics_model
from eval.can_env import CanEnv
from eval.fidelity import compare_cases, load_cases
from eval.scene import export_scene


def parked_contacts(scene, d) -> int:
    ids, m = scene.parked_bodies, scene.model
    return sum(m.geom_bodyid[c.geom[0]] in ids or m.geom_bodyid[c.geom[1]] in ids for c in d.contact[:d.ncon])


def _forwarded(c):
    d = copy_data(c["scene"].model, c["start"].data)
    mujoco.mj_forward(c["scene"].model, d)
    return d


def live_states(path, states):
    cases = load_cases(path)[:states]
    if not cases[0]["scene"].parked_bodies:
        raise SystemExit(f"{path} names no parked bodies: record the cases again with this code "
                         "(diffsim-guide check-sim --states 100 --save-cases FILE)")
    theirs = total = resting = 0
    for c in cases:
        d = _forwarded(c)
        k = parked_contacts(c["scene"], d)
        theirs, total, resting = theirs + k, total + d.ncon, resting + (k > 0)
    print(f"live states: the parked objects rest on the floor in {resting} of {len(cases)}, with {theirs} of the "
          f"{total} contacts")
    variants = {"as it is": {"prune_parked": False}, "parked objects pruned": {"prune_parked": True}}
    engines = {}
    for name, opts in variants.items():  # built and compiled before the timing
        for c in cases:
            key = (name, id(c["scene"].model))
            if key not in engines:
                engines[key] = MujocoEngine(c["scene"], threads=1, **opts)
                engines[key].rollout(c["start"], c["actions"][None])
    times = {name: [] for name in variants}
    for _ in range(7):
        for name in variants:
            t = time.perf_counter()
            for c in cases:
                eng = engines[(name, id(c["scene"].model))]
                eng.set_scene(c["scene"])
                eng.rollout(c["start"], c["actions"][None])
            times[name].append((time.perf_counter() - t) / len(cases))
    a, b = (1e3 * np.median(v) for v in times.values())
    print(f"the C engine's 16-step rollout from these states: {a:.1f} ms as it is, {b:.1f} ms pruned -> {a / b:.2f}x "
          f"(median of 7 alternating passes)")
    for name, opts in variants.items():
        r = compare_cases(cases, "mujoco", engine_options=opts)
        rep = r["reproducible"]
        print(f"C engine against robosuite, {r['states']} cases, {name}: within 1e-4 in {100 * r['fraction_within_1e-4']:.0f}%, "
              f"{rep['within']} of the {rep['states']} that robosuite reproduces within 1e-4, {len(r['beyond_floors'])} "
              f"beyond 10x robosuite's floors; median can deviation {r['median']['can_pos_m']:.1e} m, largest "
              f"{r['max']['can_pos_m']:.1e} m / {r['max']['can_rot_rad']:.1e} rad")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--cases")
    p.add_argument("--states", type=int, default=30)
    args = p.parse_args()
    if args.cases:
        live_states(args.cases, args.states)
    env = CanEnv()
    env.reset(3)
    e = env.env
    scene = export_scene(env)
    m = scene.model
    pruned = physics_model(scene)
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, e.sim.data._data)
    for k in range(400):
        mujoco.mj_step(m, d)
        if k in (0, 5, 50, 399):
            print(f"after physics step {k + 1:3d}: {d.ncon} contacts, {parked_contacts(scene, d)} of them the parked objects'")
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
