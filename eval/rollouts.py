"""On-policy data for the world model: the policy's own episodes, recorded.

A world model trained on demonstrations alone has seen the expert's grasps and carries, not the
policy's; guidance then asks it about the policy's chunks, and about guided ones. This runs the
policy (any methods of ``eval.runner``, optionally with Gaussian noise on the executed arm
actions) on seeds disjoint from the demonstrations' and the evaluation's, and writes the state
vectors and executed actions in the arrays format of ``eval.tasks.robomimic`` (``train_*`` and
``valid_*``, split by seed, so that a validation scene is never trained on). ``train-wm`` reads
it beside the demonstrations. Failed episodes are kept: a missed grasp is data too.

The episodes go through ``run_evaluation``, so a killed collection resumes with ``--resume``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from diffsim_guide import jsonio
from diffsim_guide.types import Task
from eval.config import EvalConfig
from eval.runner import run_evaluation


def collect(task: Task, config: EvalConfig, methods: list[str], episodes: int, out_dir, workers: int = 1, resume: bool = False,
            valid_fraction: float = 0.1, split_seed: int = 0, successful_only: bool = False, first: int = 0,
            setup: dict | None = None) -> dict:
    """Run ``methods`` on ``episodes`` rollout seeds each; write ``out_dir/rollouts.npz`` (with
    ``successful_only``, only the episodes that succeeded: no tumbling cans, no missed grasps).
    ``first``: the index of the first rollout seed, so that a second round gets new scenes."""
    out_dir = Path(out_dir)
    seeds = [task.rollout_seed_base + first + i for i in range(episodes)]
    eps = run_evaluation(task, dataclasses.replace(config, record=True), methods, seeds, out_dir, workers=workers,
                         resume=resume, setup=setup)
    eps = [e for e in eps if e["method"] in methods and e["seed"] in seeds and (e["success"] or not successful_only)]
    rng = np.random.default_rng(split_seed)
    valid_seeds = set(rng.permutation(seeds)[: int(round(valid_fraction * len(seeds)))].tolist())
    split = {"train": [e for e in eps if e["seed"] not in valid_seeds], "valid": [e for e in eps if e["seed"] in valid_seeds]}
    path = out_dir / ("rollouts_successful.npz" if successful_only else "rollouts.npz")
    write_arrays(split, path)
    summary = {"path": str(path),
        "episodes": len(eps), "methods": methods, "action_noise": config.action_noise, "successful_only": successful_only,
        "train_episodes": len(split["train"]), "valid_episodes": len(split["valid"]),
        "steps": int(sum(len(e["actions"]) for e in eps)),
        "success": float(np.mean([e["success"] for e in eps])) if eps else None,
    }
    path.with_suffix(".summary.json").write_text(jsonio.dumps(summary, indent=1))
    return summary


def write_arrays(split: dict[str, list[dict]], path) -> None:
    """Episodes (with ``states`` and ``actions``) as the .npz of ``eval.tasks.robomimic.load_arrays``;
    no policy observations (``{split}_obs`` has zero columns)."""
    arrays = {}
    for name, eps in split.items():
        states = [np.asarray(e["states"], np.float32) for e in eps]
        actions = [np.asarray(e["actions"], np.float32) for e in eps]
        for s, a in zip(states, actions):
            if len(s) != len(a):
                raise ValueError(f"an episode has {len(s)} states for {len(a)} actions")
        arrays[f"{name}_lengths"] = np.array([len(a) for a in actions], dtype=np.int64)
        arrays[f"{name}_states"] = np.concatenate(states) if eps else np.zeros((0, 1), np.float32)
        arrays[f"{name}_actions"] = np.concatenate(actions) if eps else np.zeros((0, 1), np.float32)
        arrays[f"{name}_obs"] = np.zeros((len(arrays[f"{name}_states"]), 0), np.float32)
        arrays[f"{name}_seeds"] = np.array([e["seed"] for e in eps], dtype=np.int64)
        arrays[f"{name}_methods"] = np.array([e["method"] for e in eps], dtype="S")
    tmp = Path(path).with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)
