"""The state vectors of a lockstep gradient's rollout: the scene's observer one world and step
at a time, against its batched form, side by side.

    python benchmarks/observe_batch.py [--episodes 50] [--horizon 16]

On a GPU the Warp engine's finite differences of B episodes roll B x 193 worlds over 16 actions
and bring back every world's state after every action: 154,400 state vectors at B = 50. The
engine observed them on the host one at a time (fresh kinematics, then ``scene.observe``), the
batch's spare worlds included; it now computes the kinematics on the device and calls
``scene.observe.batch`` once. This times both on this machine's CPU over the same states (one
live state of the task, repeated), checks that they agree, and prints the ratio.
"""

import argparse
import time

import mujoco
import numpy as np

from diffsim_guide.sim.mujoco_engine import fresh_state
from eval.tasks import get_task


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="can")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--horizon", type=int, default=16)
    p.add_argument("--sample", type=int, default=5000, help="states timed one at a time (the rest extrapolated)")
    args = p.parse_args()
    task = get_task(args.task)
    env = task.make_env()
    env.reset(task.eval_seed_base)
    for _ in range(40):
        env.step(np.zeros(task.action_dim))
    scene, start = env.scene(), env.get_state()
    if not hasattr(scene.observe, "batch"):
        raise SystemExit(f"the {task.name} task's observer has no batched form")
    m, d = scene.model, mujoco.MjData(scene.model)
    d.qpos[:], d.qvel[:] = start.data.qpos, start.data.qvel
    mujoco.mj_kinematics(m, d)
    k = args.episodes * (2 * args.horizon * 6 + 1) * args.horizon
    n = min(args.sample, k)
    t = time.perf_counter()
    one = [fresh_state(scene, d, start.data.qpos, start.data.qvel) for _ in range(n)]
    per_state = (time.perf_counter() - t) / n
    arrays = [np.broadcast_to(getattr(d, a), (k, *getattr(d, a).shape)).copy()
              for a in ("xpos", "xquat", "site_xpos", "qpos", "qvel")]
    t = time.perf_counter()
    batch = scene.observe.batch(*arrays)
    t_batch = time.perf_counter() - t
    err = float(np.abs(batch[:n] - np.stack(one)).max())
    print(f"{task.name}: {k} states ({args.episodes} episodes x {2 * args.horizon * 6 + 1} worlds x {args.horizon} steps)")
    print(f"one at a time  {per_state * k:8.2f} s  ({per_state * 1e6:.1f} us per state, {n} timed)")
    print(f"batched        {t_batch:8.2f} s")
    print(f"ratio          {per_state * k / t_batch:8.1f}x   largest difference {err:.1e}")


if __name__ == "__main__":
    main()
