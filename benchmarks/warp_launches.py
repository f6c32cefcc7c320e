"""Kernel launches per physics substep of the Warp engine, with and without the model's sensors,
on any Warp device (the CPU included: the count, unlike the time, does not depend on it).

On a GPU, a one-world rollout costs about 5 us per launch (``benchmarks/warp_profile.py``), so
the count is what a substep's latency is made of. The sensors feed nothing back into the
physics, and the rollouts with and without them are compared here to the bit.

    python benchmarks/warp_launches.py --cases FILE [--device cpu] [--case 0]
"""

import argparse
from collections import Counter

import numpy as np

from diffsim_guide.sim.warp_engine import WarpEngine, wp
from eval.fidelity import load_cases


def count_launches(eng: WarpEngine, start) -> Counter:
    """Launches by kernel over one uncaptured action step (all substeps) of one world."""
    counts = Counter()
    originals = {name: getattr(wp, name) for name in ("launch", "launch_tiled")}

    def counting(name):
        def launch(kernel, *a, **k):
            counts[kernel.key] += 1
            return originals[name](kernel, *a, **k)
        return launch

    eng._ensure(1, start)
    eng._load(np.arange(1), [start])
    for name in originals:  # mujoco_warp looks them up at every call
        setattr(wp, name, counting(name))
    try:
        eng._substeps()
    finally:
        for name, f in originals.items():
            setattr(wp, name, f)
    return counts


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", required=True, help="cases saved by check-sim --save-cases")
    p.add_argument("--device", default="cpu")
    p.add_argument("--case", type=int, default=0)
    args = p.parse_args()
    c = load_cases(args.cases)[args.case]
    scene, start, actions = c["scene"], c["start"], c["actions"]
    out = {}
    for sensors in (True, False):
        eng = WarpEngine(scene, device=args.device, graph=False, sensors=sensors)
        counts = count_launches(eng, start)
        out[sensors] = (counts, eng.rollout(start, actions[None]))
        print(f"sensors {'on ' if sensors else 'off'}: {sum(counts.values()) / scene.substeps:.1f} launches per substep "
              f"({len(counts)} distinct kernels)")
    (on, s_on), (off, s_off) = out[True], out[False]
    gone = {k: (v - off.get(k, 0)) / scene.substeps for k, v in on.items() if v != off.get(k, 0)}
    print("launches per substep that the sensors add: " + ", ".join(f"{k} {v:g}" for k, v in sorted(gone.items(), key=lambda kv: -kv[1])))
    print(f"states over the {len(actions)}-step chunk identical with and without sensors: {np.array_equal(s_on, s_off)}")


if __name__ == "__main__":
    main()
