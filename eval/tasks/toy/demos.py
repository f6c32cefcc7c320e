"""The toy task's scripted demonstrator: to the goal along an arc above the line (y up to
0.15-0.25 m) or below it (y down to -0.05 to -0.15 m), half and half, as a proportional
controller on a moving target."""

from __future__ import annotations

import numpy as np

from eval.tasks.robomimic import Episode, write_dataset
from eval.tasks.toy.task import GOAL, STATE_LAYOUT, ToyEnv

DEMO_SEED_STRIDE = 1000


def record_demo(env: ToyEnv, seed: int, steps: int = 60) -> Episode | None:
    rng = np.random.default_rng(seed)
    bulge = rng.uniform(0.15, 0.25) if rng.random() < 0.5 else -rng.uniform(0.05, 0.15)
    env.reset(seed)
    obs: dict[str, list] = {k: [] for k, _ in STATE_LAYOUT}
    actions, states, success = [], [], False
    for t in range(steps):
        o = env.obs()
        for k in obs:
            obs[k].append(o[k])
        s = min(1.0, (t + 4) / 40)  # progress of the target along the arc
        target = np.array([GOAL[0] * s, bulge * np.sin(np.pi * s)])
        a = np.clip(4.0 * (target - o["hand_pos"]) - 1.0 * o["hand_vel"], -1.0, 1.0)
        states.append(env.get_state().data.qpos.copy())
        _, success = env.step(a)
        actions.append(a)
        if success:
            break
    if not success:
        return None
    T = len(actions)
    return Episode(obs={k: np.array(v) for k, v in obs.items()}, actions=np.array(actions), states=np.array(states),
                   rewards=np.zeros(T), dones=np.r_[np.zeros(T - 1), 1.0], attrs={"seed": seed, "bulge_m": float(bulge)})


def generate(num: int, out, seed: int = 0) -> dict:
    if num < 1:
        raise ValueError("--num must be at least 1")
    env, attempts = ToyEnv(), 0
    episodes: list[Episode] = []
    while len(episodes) < num:
        if attempts >= 2 * num + 10:
            raise RuntimeError(f"only {len(episodes)} of {num} toy demonstrations succeeded")
        ep = record_demo(env, seed * DEMO_SEED_STRIDE + attempts)
        attempts += 1
        if ep is not None:
            episodes.append(ep)
    write_dataset(out, episodes, {"env_name": "toy_reach"}, seed=seed)
    above = float(np.mean([e.attrs["bulge_m"] > 0 for e in episodes]))
    return {"demos": len(episodes), "attempts": attempts, "above_the_line": above}
