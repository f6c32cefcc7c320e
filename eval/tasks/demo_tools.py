"""What the scripted demonstrators of the robosuite tasks share: their mode weights as a command
line writes them, OSC_POSE actions toward a goal pose, and the attempt loop that keeps the
successful demonstrations in seed order (so that the dataset does not depend on ``--workers``)."""

from __future__ import annotations

import argparse
import multiprocessing as mp

import numpy as np
from tqdm import tqdm

POS_SCALE_M = 0.05  # OSC_POSE: one unit of translational action moves the goal 5 cm
ROT_SCALE_RAD = 0.5  # and one unit of rotational action 0.5 rad


def parse_weights(text: str, example: str) -> dict:
    """'a=0.25,b=0.75' -> {'a': 0.25, 'b': 0.75}: a demonstrator's mode weights (``--mixture``);
    ``example`` is shown in the error for any other text."""
    out = {}
    for part in text.split(","):
        try:
            k, v = part.split("=")
            out[k.strip()] = float(v)
        except ValueError:
            raise argparse.ArgumentTypeError(f"mixture must look like {example!r}, got {text!r}") from None
    return out


def pick_mode(rng: np.random.Generator, mixture: dict, modes: tuple) -> str:
    """A mode drawn from ``mixture``'s weights; unknown modes and bad weights refused."""
    unknown = sorted(set(mixture) - set(modes))
    if unknown:
        raise ValueError(f"unknown mode {unknown[0]!r}; the demonstrator's modes are {', '.join(modes)}")
    names = list(mixture)
    p = np.array([mixture[m] for m in names], dtype=float)
    if np.any(p < 0) or p.sum() <= 0:
        raise ValueError(f"mixture weights must be non-negative and not all zero: {mixture}")
    return names[rng.choice(len(names), p=p / p.sum())]


def pos_action(now, goal, limit: float, gain: float = 1.0) -> np.ndarray:
    """The translational action toward ``goal`` (m), clipped to ``limit`` of the range."""
    return np.clip(gain * (np.asarray(goal) - now) / POS_SCALE_M, -limit, limit)


def rot_action(R_now, R_goal, limit: float) -> np.ndarray:
    """The rotational action (scipy Rotations, world frame) toward ``R_goal``, clipped."""
    return np.clip((R_goal * R_now.inv()).as_rotvec() / ROT_SCALE_RAD, -limit, limit)


def collect(num: int, seeds, work, args: tuple, workers: int = 1) -> tuple[list, list[dict]]:
    """Run ``work((seed, *args)) -> (episode or None, info)`` over ``seeds`` until ``num``
    episodes succeeded, ``workers`` processes at a time; returns (episodes, every attempt's info),
    both in seed order. ``work`` must be a module-level function (the pool pickles it)."""
    seeds = iter(seeds)
    episodes, infos = [], []
    pool = mp.get_context("spawn").Pool(workers) if workers > 1 else None
    bar = tqdm(total=num, desc="demos", unit="demo")
    try:
        while len(episodes) < num:
            batch = [s for s in (next(seeds, None) for _ in range(max(workers, 1))) if s is not None]
            if not batch:
                raise RuntimeError(f"only {len(episodes)} of {num} demonstrations succeeded in {len(infos)} attempts")
            jobs = [(s, *args) for s in batch]
            for ep, info in (pool.map(work, jobs) if pool else map(work, jobs)):  # in seed order
                infos.append(info)
                if ep is not None and len(episodes) < num:
                    episodes.append(ep)
                    bar.update(1)
            bar.set_postfix(failed=sum(not i["success"] for i in infos))
    finally:
        bar.close()
        if pool:
            pool.close()
    return episodes, infos
