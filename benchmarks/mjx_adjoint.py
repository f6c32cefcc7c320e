"""The mjx engine's cost, side by side with MuJoCo C's, per 16-action chunk of the Can scene:

- one rollout: MuJoCo C against MJX (the first state's MJX calls compile: left out of the medians);
- one gradient: MJX's adjoint (forward pass with its pullback, then the pullback of one
  cotangent) against MuJoCo C's central differences (96 perturbed entries).

    python benchmarks/mjx_adjoint.py [--cases FILE] [--states 3]

``--cases``: states saved by ``diffsim-guide check-sim --save-cases FILE`` (no robosuite
needed: the benchmark runs on a machine with mujoco, mujoco-mjx and JAX alone, a GPU one
included); without it, ``--states`` fresh ones are recorded with robosuite. JAX's device is
its default (``JAX_PLATFORMS=cpu`` to choose the CPU).
"""

import argparse
import time

import numpy as np

from diffsim_guide.dynamics import make_engine
from diffsim_guide.sim.gradients import jacobian_fd


def _cases(args):
    from eval.fidelity import load_cases

    if args.cases:
        return load_cases(args.cases)[: args.states]
    from eval.fidelity import demo_starts, record_cases
    from eval.tasks.can import TASK
    from eval.tasks.robomimic import read_dataset

    eps, _ = read_dataset(TASK.default_valid_data, TASK.state_layout, split="valid")
    return record_cases(TASK, demo_starts(eps, args.states, TASK.prediction_horizon), TASK.prediction_horizon)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cases", help="cases saved by check-sim --save-cases")
    p.add_argument("--states", type=int, default=3)
    args = p.parse_args()
    try:
        import jax
        from mujoco import mjx  # noqa: F401
    except ImportError as e:
        print(f"skipped: the mjx engine needs the [mjx] extra ({e}): pip install -e '.[mjx]'")
        return

    cases = _cases(args)
    scene = cases[0]["scene"]
    c_engine, x_engine = make_engine("mujoco", scene, threads=1), make_engine("mjx", scene)
    print(f"JAX {jax.__version__} on {jax.devices()[0]}; {len(cases)} states of {len(cases[0]['actions'])} actions")
    rows = []
    for c in cases:
        if c["scene"].model is not scene.model:  # another model (robosuite's hard reset): another compile
            continue
        c_engine.set_scene(c["scene"])  # the episode's posture (the mjx engine takes it as an input)
        times = {}
        t = time.perf_counter()
        c_engine.rollout(c["start"], c["actions"][None])
        times["c_rollout"] = time.perf_counter() - t
        t = time.perf_counter()
        x_engine.rollout(c["start"], c["actions"][None], postures=c["scene"].controller.initial_joint[None])
        times["mjx_rollout"] = time.perf_counter() - t
        t = time.perf_counter()
        states, pullback = x_engine.adjoint(c["start"], c["actions"], posture=c["scene"].controller.initial_joint)
        g = pullback(np.ones_like(states))
        times["mjx_adjoint"] = time.perf_counter() - t
        t = time.perf_counter()
        jacobian_fd(c_engine, c["start"], c["actions"], step=1e-2, frozen=(6,))
        times["c_fd"] = time.perf_counter() - t
        rows.append(times)
        print(f"state seed {c['seed']} step {c['t']}: " + ", ".join(f"{k} {v:.2f} s" for k, v in times.items())
              + f"; adjoint finite: {bool(np.isfinite(g).all())}", flush=True)
    # the first state's MJX calls compile (or load JAX's disk cache): the medians leave it out
    steady = rows[1:] or rows
    med = {k: float(np.median([r[k] for r in steady])) for k in rows[0]}
    print(f"medians over {len(steady)} state(s){'' if len(rows) > 1 else ' (the first: compile included)'}: "
          f"{', '.join(f'{k} {v:.2f} s' for k, v in med.items())}")
    print(f"mjx rollout / C rollout: {med['mjx_rollout'] / med['c_rollout']:.1f}x; "
          f"mjx adjoint / C FD gradient: {med['mjx_adjoint'] / med['c_fd']:.1f}x; "
          f"mjx adjoint / mjx rollout: {med['mjx_adjoint'] / med['mjx_rollout']:.1f}x")


if __name__ == "__main__":
    main()
