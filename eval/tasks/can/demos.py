"""Generate scripted demonstrations: attempts, discards, the dataset and its summary."""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from diffsim_guide import jsonio
from diffsim_guide.types import check_finite
from eval.tasks.can.demonstrator import (
    DEFAULT_MIXTURE,
    ScriptedExpert,
    params_dict,
    sample_params,
)
from eval.tasks.can.env import HORIZON, CanEnv
from eval.tasks.can.metrics import LIMIT_DEG, episode_tilt_stats
from eval.tasks.can.signals import STATE_LAYOUT
from eval.tasks.can.task import TASK
from eval.tasks.demo_tools import collect, record
from eval.tasks.robomimic import Episode, write_dataset

log = logging.getLogger(__name__)

DEMO_SEED_STRIDE = 1_000_000  # attempt j of --seed s uses episode seed s * STRIDE + j (below TASK.eval_seed_base)


@dataclass(frozen=True)
class DemoNoise:
    """DART-style perturbation: Gaussian offsets added to the executed translation and rotation
    actions (action units, the gripper untouched), each held for ``hold`` steps, while the
    expert's own action at each state is recorded as the label. A held offset b moves the
    arm's steady state by b * 5 cm (OSC_POSE's delta goal) until the next draw, like a
    policy's chunk that is a little off; then ``gap`` steps run clean, in which the expert, a
    feedback controller, comes back. A policy that predicts 16-step chunks learns from the
    windows whose 16 executed steps are all clean (``train-policy`` keeps only those): their
    start is off the expert's path, their labels are the expert's way back, and no label in
    them answers noise that the policy could not foresee. Only the
    expert's ``phases`` are perturbed: the reach to the grasp."""

    pos: float = 0.0
    rot: float = 0.0
    hold: int = 8
    gap: int = 24  # clean steps after each held offset: the expert's recovery, unperturbed
    # where the policy misses its grasps, with a scale per arm-action dimension (x y z, rotation):
    # noise in the carry or the lowering swings the grasped can (tilting upright carries), and
    # vertical or full-size noise in the descent knocks it over
    phases: tuple = (("approach", (1.0,) * 6), ("descend", (0.25, 0.25, 0.0, 0.25, 0.25, 0.25)))

    def __post_init__(self):
        check_finite("--noise-pos", self.pos)
        check_finite("--noise-rot", self.rot)
        if self.pos < 0 or self.rot < 0:
            raise ValueError(f"noise standard deviations must be non-negative, got pos={self.pos}, rot={self.rot}")
        if self.hold < 1 or self.gap < 0:
            raise ValueError(f"noise hold must be at least 1 step and gap non-negative, got {self.hold}, {self.gap}")

    @property
    def active(self) -> bool:
        return self.pos > 0 or self.rot > 0

    def apply(self, action: np.ndarray, offset: np.ndarray, phase: str) -> np.ndarray:
        """The executed action: ``action`` plus ``offset`` scaled for ``phase``, the gripper as
        the expert set it (unperturbed outside ``phases``)."""
        scale = dict(self.phases).get(phase)
        if scale is None:
            return action
        return np.r_[np.clip(action[:6] + offset * np.asarray(scale), -1.0, 1.0), action[6:]]

    def offsets(self, rng: np.random.Generator, steps: int) -> np.ndarray:
        """[steps, 6] arm-action offsets: ``hold`` steps of one draw, ``gap`` steps of zeros,
        repeated, from a random phase of the cycle."""
        cycle = self.hold + self.gap
        n = -(-steps // cycle) + 1
        draws = rng.normal(0.0, 1.0, (n, 6)) * np.r_[np.full(3, self.pos), np.full(3, self.rot)]
        on = (np.arange(cycle) < self.hold)[None, :, None]
        pattern = (draws[:, None, :] * on).reshape(n * cycle, 6)
        start = int(rng.integers(cycle))
        return pattern[start:start + steps]


def record_demo(env: CanEnv, seed: int, mixture: dict | None = None,
                noise: DemoNoise = DemoNoise()) -> tuple[Episode | None, dict]:
    """Run the expert once. Returns (episode or None if it failed, info)."""
    params = sample_params(np.random.default_rng(seed), mixture)
    offsets = noise.offsets(np.random.default_rng([seed, 1]), HORIZON)  # its own stream: params do not depend on it
    perturb = (lambda a, t, phase: noise.apply(a, offsets[t], phase)) if noise.active else None
    rec = record(env, ScriptedExpert(params), seed, [k for k, _ in STATE_LAYOUT], HORIZON, TASK.steps_after_success,
                 perturb)
    stats = episode_tilt_stats(np.array(rec.states), env.in_bin, env.can_z0)
    del stats["tilt_deg"]
    info = {"seed": seed, "mode": params.mode, "success": rec.success_at is not None, "steps": len(rec.actions), **stats}
    if rec.success_at is None:
        return None, info
    attrs = {"seed": seed, "mode": params.mode, "params": params_dict(params), "max_tilt_deg": stats["max_tilt_deg"],
             "window": stats["window"], "noise": asdict(noise)}
    return rec.episode(env, attrs, labelled=noise.active), info


_worker_env: CanEnv | None = None


def _work(args):
    global _worker_env
    seed, mixture, noise = args
    if _worker_env is None:
        _worker_env = CanEnv()
    return record_demo(_worker_env, seed, mixture, noise)


def generate(num: int, out, seed: int = 0, mixture: dict | None = None, workers: int = 1, max_attempts: int | None = None,
             noise: DemoNoise = DemoNoise()) -> dict:
    """Record ``num`` successful demonstrations into ``out``; failed attempts are counted and dropped.

    Writes ``out`` (HDF5), ``<out>.summary.json`` and ``<out>.tilt_hist.png``. Returns the summary.
    """
    if num < 1:
        raise ValueError("--num must be at least 1")
    mixture = mixture or DEFAULT_MIXTURE
    max_attempts = max_attempts or 2 * num + 10
    out = Path(out)
    t0 = time.time()
    seeds = range(seed * DEMO_SEED_STRIDE, seed * DEMO_SEED_STRIDE + max_attempts)
    episodes, infos = collect(num, seeds, _work, (mixture, noise), workers)
    env = CanEnv() if _worker_env is None else _worker_env
    write_dataset(out, episodes, env.env_args(), seed=seed)
    kept = [e.attrs for e in episodes]
    tilts = np.array([k["max_tilt_deg"] for k in kept])
    summary = {
        "demos": len(episodes),
        "attempts": len(infos),
        "failed": sum(not i["success"] for i in infos),
        "success_rate": float(np.mean([i["success"] for i in infos])),
        "mixture": mixture,
        "noise": asdict(noise),
        "per_mode": {m: sum(k["mode"] == m for k in kept) for m in sorted({k["mode"] for k in kept})},
        "violating_fraction": float(np.mean(tilts > LIMIT_DEG)),
        "max_tilt_deg": {"min": float(tilts.min()), "median": float(np.median(tilts)), "max": float(tilts.max())},
        "steps_mean": float(np.mean([e.num_samples for e in episodes])),
        "failed_attempts": [{k: i[k] for k in ("seed", "mode", "steps", "max_tilt_deg_episode")} for i in infos if not i["success"]],
        "wall_s": round(time.time() - t0, 1),
        "command_seed": seed,
    }
    out.with_suffix(".summary.json").write_text(jsonio.dumps(summary, indent=2))
    _tilt_histogram(tilts, [k["mode"] for k in kept], out.with_suffix(".tilt_hist.png"))
    return summary


def _tilt_histogram(tilts, modes, path):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    bins = np.linspace(0, max(35.0, float(np.max(tilts)) + 1), 36)
    for m in sorted(set(modes)):
        ax.hist([t for t, mm in zip(tilts, modes) if mm == m], bins=bins, alpha=0.7, label=m)
    ax.axvline(LIMIT_DEG, color="k", ls="--", lw=1, label=f"{LIMIT_DEG:g} deg limit")
    ax.set_xlabel("max tilt in transport window (deg)")
    ax.set_ylabel("demonstrations")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
