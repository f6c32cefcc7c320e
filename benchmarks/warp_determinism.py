"""Where the Warp engine's rollouts differ: run to run, in a batch against alone, and between
copies of one world in one batch.

    python benchmarks/warp_determinism.py [--device cuda:0] [--episodes 8] [--repeats 3]

B live episodes of the task (each reset with its own seed and stepped 40 random actions, as in
``sim_batch.py``), one random 16-action chunk each, rolled by the ``warp`` backend's
``Dynamics.states`` (no gradient):

- the B chunks in one batch, ``--repeats`` times: the largest run-to-run state difference per
  episode and the first action step where it exceeds ``--tol``;
- each chunk alone, ``--repeats`` times, and the batch against alone;
- each chunk in a batch of B copies of itself: the copies' largest spread in one run (copies
  start from the same bits, so any spread is the engine's order of operations, not the scene),
  and the first copy against the chunk alone (the batch's size, not its content);
- the scene's own sensitivity: every start velocity nudged by ``--nudge`` (float32 rounding's
  size), rolled by MuJoCo C in float64 and by the Warp engine, against the same start unnudged;
- with ``--variants EP ...``, whether an engine option removes that growth on those episodes: a
  fresh Warp engine per option (the default; the constraint solver run to its iteration cap;
  multi-contact CCD off; 4x the CCD iterations at 1/100 the CCD tolerance; the parked objects'
  collisions pruned), each chunk rolled from its start and from the nudged start;
- with ``--gradients``, what that does to guidance: each chunk's FD gradient (of the summed
  tilt and end-effector height, as in ``sim_batch.py``) from the Warp engine alone, from the
  Warp engine in the batch, and from MuJoCo C; the cosines between them.

State differences are in the task's state layout; the largest entries are named. A chaotic
phase (contact) grows any difference of rounding, so a nonzero number is not a bug by itself:
the copies line separates a rounding source from a batch-composition one.
"""

import argparse
import copy
import dataclasses

import mujoco
import numpy as np
import torch

from diffsim_guide.dynamics import make_dynamics
from diffsim_guide.types import SimConfig
from eval.tasks import get_task


def _largest(diff: np.ndarray, names: list[str], k: int = 3) -> str:
    """The k state entries with the largest difference over a [..., H, D] array."""
    per = diff.reshape(-1, diff.shape[-1]).max(0)
    top = np.argsort(per)[::-1][:k]
    return ", ".join(f"{names[i]} {per[i]:.1e}" for i in top)


def _first_above(diff: np.ndarray, tol: float):
    """The first action step (over [H, D]) whose difference exceeds tol, or None."""
    steps = np.nonzero(diff.max(-1) > tol)[0]
    return int(steps[0]) if len(steps) else None


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="can")
    p.add_argument("--device", help="the Warp device (cuda:0, cpu; default Warp's)")
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--warmup", type=int, default=40, help="random actions each episode is stepped before its chunk")
    p.add_argument("--tol", type=float, default=1e-5)
    p.add_argument("--nudge", type=float, default=1e-6, help="rad/s or m/s added to every start velocity")
    p.add_argument("--gradients", action="store_true", help="also compare the chunks' FD gradients (minutes on a CPU)")
    p.add_argument("--variants", type=int, nargs="+", metavar="EP",
                   help="also try engine options against the nudge's growth on these episodes")
    args = p.parse_args()
    if args.episodes < 2 or args.repeats < 2:
        p.error("--episodes and --repeats must be at least 2")
    if args.variants and not all(0 <= i < args.episodes for i in args.variants):
        p.error(f"--variants are episodes 0 to {args.episodes - 1}")
    task = get_task(args.task)
    sim = SimConfig(**({"device": args.device} if args.device else {}))
    dyn = make_dynamics("warp", task, sim=sim)
    rng = np.random.default_rng(0)
    envs = []
    for b in range(args.episodes):
        env = task.make_env()
        env.reset(task.eval_seed_base + b)
        for _ in range(args.warmup):
            env.step(rng.uniform(-1, 1, task.action_dim))
        dyn.begin_episode(env)
        envs.append(env)
    starts = [dyn.start(env) for env in envs]
    ref = make_dynamics("mujoco", task, sim=SimConfig(threads=1))
    ref_starts = []
    for env in envs:
        ref.begin_episode(env)
        ref_starts.append(ref.start(env))
    B = len(starts)
    actions = torch.as_tensor(rng.uniform(-1, 1, (B, 16, task.action_dim)), dtype=torch.float32)
    names = [f"{key}[{j}]" if size > 1 else key for key, size in task.state_layout for j in range(size)]

    def roll(rows: list[int], dynamics=dyn, at=None) -> np.ndarray:
        """Episodes ``rows``' chunks from their starts (or from ``at``, one start per row)."""
        at = [starts[i] for i in rows] if at is None else at
        return dynamics.states(at, actions[rows]).double().numpy()

    def nudged(start, model):
        return start._replace(state=_nudged(start.state, model, args.nudge))

    roll(list(range(B)))  # untimed: compiles and captures
    batch = np.stack([roll(list(range(B))) for _ in range(args.repeats)])  # [R, B, H, D]
    alone = np.stack([np.stack([roll([i])[0] for i in range(B)]) for _ in range(args.repeats)])
    print(f"{task.name}, warp engine{' on ' + args.device if args.device else ''}: {B} episodes, "
          f"{args.repeats} runs, 16-action chunks; largest state difference (first step above {args.tol:g})")
    heads = ("batch run-to-run", "alone run-to-run", "batch vs alone", "copies in one batch", "copies vs alone",
             "C engine, nudged", "warp, nudged")
    print(f"{'episode':>8s} " + " ".join(f"{h:>22s}" for h in heads))
    worst = {}
    for i in range(B):
        copies = roll([i] * B)
        model = envs[i].scene().model
        cells = {
            "batch run-to-run": np.abs(batch[1:, i] - batch[0, i]).max(0),
            "alone run-to-run": np.abs(alone[1:, i] - alone[0, i]).max(0),
            "batch vs alone": np.abs(batch[0, i] - alone[0, i]),
            "copies in one batch": np.abs(copies[1:] - copies[0]).max(0),
            "copies vs alone": np.abs(copies[0] - alone[0, i]),
            "C engine, nudged": np.abs(roll([i], ref, [nudged(ref_starts[i], model)])[0]
                                       - roll([i], ref, [ref_starts[i]])[0]),
            "warp, nudged": np.abs(roll([i], dyn, [nudged(starts[i], model)])[0] - alone[0, i]),
        }
        row = [f"{d.max():9.2e} ({_first_above(d, args.tol)})" for d in cells.values()]
        print(f"{i:8d} " + " ".join(f"{c:>22s}" for c in row), flush=True)
        for k, d in cells.items():
            if k not in worst or d.max() > worst[k][0]:
                worst[k] = (float(d.max()), i, d)
    for k, (v, i, d) in worst.items():
        print(f"{k}: largest {v:.2e} (episode {i}): {_largest(d, names)}")
    if args.gradients:
        _gradients(args, dyn, ref, starts, ref_starts, actions)
    if args.variants:
        _variants(args, envs, actions.double().numpy())


def _nudged(state, model, by: float):
    """A copy of the SimState with every velocity raised by ``by``."""
    data = mujoco.MjData(model)
    mujoco.mj_copyData(data, model, state.data)
    data.qvel[:] += by
    return dataclasses.replace(state, data=data)


VARIANTS = {
    "default": {},
    "solver to its 100 iterations (tolerance 0)": {"tolerance_zero": True},
    "multi-contact CCD off": {"no_multiccd": True},
    "CCD iterations x4, tolerance / 100": {"ccd": True},
    "parked objects pruned": {"prune_parked": True},
}


def _variant_engine(scene, device, variant: dict):
    from diffsim_guide.sim.warp_engine import WarpEngine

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


def _variants(args, envs, actions: np.ndarray):
    print(f"engine options against the growth of a {args.nudge:g} nudge: largest state difference (first step above 1e-5)")
    for name, variant in VARIANTS.items():
        cells = []
        for i in args.variants:
            scene, start = envs[i].scene(), envs[i].get_state()
            eng = _variant_engine(scene, args.device, variant)
            a = eng.rollout(start, actions[i:i + 1])[0]
            b = eng.rollout(_nudged(start, scene.model, args.nudge), actions[i:i + 1])[0]
            d = np.abs(a - b)
            cells.append(f"episode {i}: {d.max():.2e} (from step {_first_above(d, 1e-5)})")
        print(f"{name:44s} " + "; ".join(cells), flush=True)


def _gradient(dynamics, starts, actions) -> torch.Tensor:
    a = actions.clone().requires_grad_(True)
    sig = dynamics.rollout(starts, a)
    (sig["can_tilt_deg"].sum() + sig["eef_height"].sum()).backward()
    return a.grad


def _gradients(args, dyn, ref, starts, ref_starts, actions):
    B = len(starts)
    batch = _gradient(dyn, starts, actions)
    cos = lambda x, y: float(torch.nn.functional.cosine_similarity(x.flatten(), y.flatten(), dim=0))  # noqa: E731
    print(f"FD gradients (step {dyn.sim.step:g}): cosine between estimates of the same chunk's gradient")
    print(f"{'episode':>8s} {'warp alone vs batch':>20s} {'warp alone vs C':>16s} {'warp batch vs C':>16s} "
          f"{'|warp| / |C|':>13s}")
    for i in range(B):
        alone = _gradient(dyn, [starts[i]], actions[i:i + 1])[0]
        c = _gradient(ref, [ref_starts[i]], actions[i:i + 1])[0]
        print(f"{i:8d} {cos(alone, batch[i]):20.3f} {cos(alone, c):16.3f} {cos(batch[i], c):16.3f} "
              f"{float(alone.norm() / c.norm()):13.2f}", flush=True)


if __name__ == "__main__":
    main()
