"""Lift demonstrations: the scripted lifter's attempts, the successful ones in robomimic's HDF5
layout, and a summary with a histogram of the modes' tilts and heights."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from diffsim_guide import jsonio
from eval.tasks.demo_tools import collect, record
from eval.tasks.lift.demonstrator import DEFAULT_MIXTURE, ScriptedLifter, params_dict, sample_params
from eval.tasks.lift.env import HORIZON, LiftEnv
from eval.tasks.lift.metrics import LIMIT_DEG, episode_stats
from eval.tasks.lift.signals import STATE_LAYOUT
from eval.tasks.lift.task import TASK
from eval.tasks.robomimic import Episode, write_dataset

DEMO_SEED_STRIDE = 1_000_000  # attempt j of --seed s uses episode seed s * STRIDE + j (below the evaluation seeds)


def record_demo(env: LiftEnv, seed: int, mixture: dict | None = None) -> tuple[Episode | None, dict]:
    """Run the lifter once. Returns (episode, or None when it failed; info)."""
    params = sample_params(np.random.default_rng(seed), mixture)
    rec = record(env, ScriptedLifter(params), seed, [k for k, _ in STATE_LAYOUT], HORIZON, TASK.steps_after_success)
    stats = episode_stats(np.array(rec.states), env.cube_z0)
    del stats["tilt_deg"]
    info = {"seed": seed, "mode": params.mode, "success": rec.success_at is not None, "steps": len(rec.actions), **stats}
    if rec.success_at is None:
        return None, info
    attrs = {"seed": seed, "mode": params.mode, "params": params_dict(params),
             **{k: stats[k] for k in ("max_tilt_deg", "max_height_m", "max_speed", "window")}}
    return rec.episode(env, attrs), info


_worker_env: LiftEnv | None = None


def _work(args):
    global _worker_env
    seed, mixture = args
    if _worker_env is None:
        _worker_env = LiftEnv()
    return record_demo(_worker_env, seed, mixture)


def generate(num: int, out, seed: int = 0, mixture: dict | None = None, workers: int = 1) -> dict:
    """Record ``num`` successful demonstrations into ``out`` (failed attempts counted and
    dropped); writes ``<out>.summary.json`` and ``<out>.modes.png``. Returns the summary."""
    if num < 1:
        raise ValueError("--num must be at least 1")
    mixture = mixture or DEFAULT_MIXTURE
    sample_params(np.random.default_rng(0), mixture)  # a bad mixture fails here, before any episode
    out, t0 = Path(out), time.time()
    seeds = range(seed * DEMO_SEED_STRIDE, seed * DEMO_SEED_STRIDE + 2 * num + 10)
    episodes, infos = collect(num, seeds, _work, (mixture,), workers)
    env = _worker_env or LiftEnv()
    write_dataset(out, episodes, env.env_args(), seed=seed)
    kept = [e.attrs for e in episodes]
    tilts, heights = np.array([k["max_tilt_deg"] for k in kept]), np.array([k["max_height_m"] for k in kept])
    summary = {
        "demos": len(episodes), "attempts": len(infos), "failed": sum(not i["success"] for i in infos),
        "success_rate": float(np.mean([i["success"] for i in infos])), "mixture": mixture,
        "per_mode": {m: sum(k["mode"] == m for k in kept) for m in sorted({k["mode"] for k in kept})},
        "tilt_violating_fraction": float(np.mean(tilts > LIMIT_DEG)),
        "max_tilt_deg": {"min": float(tilts.min()), "median": float(np.median(tilts)), "max": float(tilts.max())},
        "max_height_m": {"min": float(heights.min()), "median": float(np.median(heights)), "max": float(heights.max())},
        "steps_mean": float(np.mean([e.num_samples for e in episodes])),
        "failed_attempts": [{k: i[k] for k in ("seed", "mode", "steps")} for i in infos if not i["success"]],
        "wall_s": round(time.time() - t0, 1), "command_seed": seed,
    }
    out.with_suffix(".summary.json").write_text(jsonio.dumps(summary, indent=2))
    _modes_plot(kept, out.with_suffix(".modes.png"))
    return summary


def _modes_plot(kept: list[dict], path) -> None:
    """The demonstrations' maximum tilt against maximum height, one colour a mode."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 3.8))
    ax = fig.subplots()
    for m in sorted({k["mode"] for k in kept}):
        ks = [k for k in kept if k["mode"] == m]
        ax.scatter([k["max_height_m"] for k in ks], [k["max_tilt_deg"] for k in ks], s=12, label=f"{m} ({len(ks)})")
    ax.axhline(LIMIT_DEG, color="k", ls="--", lw=1)
    ax.set_xlabel("max cube height above the table (m)")
    ax.set_ylabel("max cube tilt (deg)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
