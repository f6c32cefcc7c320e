"""What the commands share: the limits on every count, checks of paths and seeds, the run's
provenance, the evaluation's configuration from the parsed options, and the options' parser groups."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from eval import threads


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value



def task_of(args):
    from eval.tasks import get_task

    return get_task(args.task)



# what one command can do on one machine: a count beyond these is a typo, refused before any work
LIMITS = {"--episodes": 100_000, "--states": 10_000, "--full": 10_000, "--first-state": 10_000,
          "--workers": 256, "--lockstep": 1024, "--rank-samples": 4096, "--num": 100_000,
          "--final-steps": 1000, "--sim-samples": 4096, "--threads": 256, "--conflict-after": 10_000}



def at_least(name: str, value: int, low: int = 1) -> None:
    """``value`` in [low, LIMITS[name]] (no upper bound for a name without one), else a one-line error."""
    if value < low:
        raise ValueError(f"{name} must be at least {low}, got {value}")
    high = LIMITS.get(name)
    if high is not None and value > high:
        raise ValueError(f"{name} must be at most {high:,}, got {value:,}")



def output_file(option: str, path) -> None:
    """Refuse, before any work, an output file that cannot be written where it is asked for: a
    folder, or a path under an existing file."""
    if not path:
        return
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{option} {path} is a folder: give the file to write")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{option} {path}: {parent} is a file, not a folder")
            break



def seed_range(name: str, first: int, count: int, low: int, high: int, what: str, given: int | None = None) -> None:
    """Seeds first .. first + count - 1 inside [low, high): one task's range for ``what``
    (evaluation, rollouts and demonstrations are kept disjoint), else a one-line error.
    ``given``: the option's own value where the seeds are offsets from ``low``."""
    if first < low or first + count > high:
        shown = first if given is None else given
        span = f"[{low:,}, {high:,})" if given is None else f"[0, {high - low:,})"
        raise ValueError(f"{name} {shown:,} with {count:,} episodes leaves the task's {what} seeds {span}")



def obs_width(task, keys) -> int | None:
    """How many numbers the observations ``keys`` are in ``task``'s state layout (None where the
    layout lacks one of them)."""
    dims = dict(task.state_layout)
    return sum(dims[k] for k in keys) if all(k in dims for k in keys) else None


def provenance(*paths, **run) -> dict:
    """What a run's setup.json records beside its configuration: the commit and the source files
    that differ from it (``dirty``), the checkpoints' sha256, where it ran (``eval.provenance.environment``) and ``run`` (workers, lockstep)."""
    from diffsim_guide.checkpoint import sha256
    from eval import provenance

    threads.torch_threads(1)  # as the evaluation's processes run, so that the record says what they use
    return {"commit": provenance.commit(), "dirty": provenance.dirty(), "sha256": {str(p): sha256(p) for p in paths if p and Path(p).is_file()},
            "environment": provenance.environment(), **run}



def config_from_args(args, task, **extra):
    """The EvalConfig of the options shared by ``eval`` and ``rollouts``: every value checked here."""
    from diffsim_guide.types import GuidanceConfig, SimConfig
    from eval.config import EvalConfig

    if args.last_k < 0:
        raise ValueError(f"--last-k must be 0 (every step) or a positive count, got {args.last_k}")
    at_least("--final-steps", args.final_steps, 0)
    at_least("--conflict-after", args.conflict_after, 0)
    at_least("--sim-samples", args.sim_samples)
    if args.no_progress and args.progress_tol is not None:
        raise ValueError("--no-progress turns off the progress rule that --progress-tol sets: pass one of them")
    progress_tol = None if args.no_progress else GuidanceConfig.progress_tol if args.progress_tol is None else args.progress_tol
    at_least("--rank-samples", args.rank_samples)
    at_least("--judge-samples", args.judge_samples)
    if args.judge_samples > 64:
        raise ValueError(f"--judge-samples {args.judge_samples}: at most 64 (each is two simulator rollouts a chunk)")
    guidance = GuidanceConfig(scale=args.scale, final_steps=args.final_steps, final_lr=args.final_lr,
                              final_keep_best=args.final_keep_best, semantics=args.semantics,
                              temperature=args.temperature, rank_samples=args.rank_samples, target=args.target,
                              last_k=args.last_k or None, truncate=args.truncate, margin=args.margin,
                              normalize=args.normalize, unit_step=args.unit_step, decline=args.decline,
                              progress_tol=progress_tol, progress_keep=args.progress_keep,
                              progress_budget=args.progress_budget, rank_keeps_task=args.rank_keeps_task,
                              progress_stall=args.progress_stall,
                              anchor=args.anchor, future=args.future, antecedents=args.antecedents,
                              judge_samples=args.judge_samples, judge_during=args.judge_during,
                              frozen_dims=task.frozen_action_dims)
    sim = SimConfig(estimator=args.sim_estimator, step=args.sim_step, samples=args.sim_samples, threads=args.sim_threads,
                    device=args.sim_device, prune_parked=args.sim_prune_parked)
    # paths as Path spells them ('./checkpoints/policy.pt' is 'checkpoints/policy.pt'), so that a resume compares them alike
    norm = lambda p: str(Path(p)) if p else p  # noqa: E731
    return EvalConfig(task=task.name, policy=norm(args.policy or task.default_policy), wm=norm(args.wm or task.default_wm),
                      spec=args.spec or task.default_spec, guidance=guidance, sim=sim, sampler=args.sampler,
                      guide_during=args.guide_during, conflict_after=args.conflict_after or None, **extra)






def valid_demos(args, task) -> list:
    """The task's validation demonstrations, the starting states of check-sim and compare-gradients."""
    from eval.tasks.robomimic import read_dataset

    path = args.data or task.default_data
    if not args.data and not Path(path).exists() and task.default_valid_data and Path(task.default_valid_data).exists():
        path = task.default_valid_data  # the shipped validation demonstrations: the same starts
    eps, _ = read_dataset(path, task.state_layout, split="valid")
    if not eps:
        raise ValueError(f"{path} has no validation demonstrations to start from")
    if len(eps) == 1:
        print(f"warning: {path} has one validation demonstration: every state is drawn from it", file=sys.stderr)
    return eps



def eval_seeds(args, task) -> list[int]:
    at_least("--episodes", args.episodes)
    first = task.eval_seed_base if args.first_seed is None else args.first_seed
    seed_range("--first-seed", first, args.episodes, task.eval_seed_base, task.rollout_seed_base, "evaluation")
    return [first + i for i in range(args.episodes)]



FOLDER_OUTPUTS = ("eval", "rollouts", "compare-gradients")  # the commands whose --out is a folder
# the folders of runs/TASK/ where a command without --out writes (rollouts: the command itself)
TASK_FOLDER_OUTPUTS = {"eval": "eval", "compare-gradients": "gradients"}



def check_out(out: Path, folder: bool) -> None:
    """``--out`` checked before any work: a folder where a folder is wanted, a file name where a
    file is, and a place this process can write in (tried with an empty folder, removed again)."""
    import tempfile

    if folder and out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    if not folder and out.is_dir():
        raise ValueError(f"--out {out} is a folder; give the file to write")
    where = out if folder else out.parent
    while not where.exists():
        where = where.parent
    if not where.is_dir():
        raise ValueError(f"--out {out}: {where} is a file, not a folder")
    try:
        os.rmdir(tempfile.mkdtemp(dir=where, prefix=".diffsim-guide-"))
    except OSError as e:
        raise ValueError(f"--out {out}: cannot write in {where} ({e.strerror})") from None



def add_run_options(v) -> None:
    """Checkpoints, formula, guidance and simulator options of ``eval`` and ``rollouts``; the
    defaults are ``GuidanceConfig``'s and ``SimConfig``'s."""
    from diffsim_guide.types import GuidanceConfig
    from eval.config import EvalConfig

    d = GuidanceConfig()
    v.add_argument("--policy", help="policy checkpoint (default: the task's shipped one)")
    v.add_argument("--wm", help="world model checkpoint of the learned dynamics (default: the task's shipped one)")
    v.add_argument("--spec", help="STL formula over the task's signals (default: the task's, for can "
                   "'G(can_tilt_deg < 5)'; 'diffsim-guide signals' lists them)")
    v.add_argument("--anchor", choices=["chunk", "episode"], default=d.anchor,
                   help="time 0 of the formula: the chunk's first predicted step (default), or the episode's first "
                   "step, the trace being the executed states followed by the prediction (deadlines such as "
                   "'F[0,300](can_bin_dist < 0)')")
    v.add_argument("--future", choices=["optimistic", "weak"], default=d.future,
                   help="with --anchor episode, the steps after the prediction: unknown, each atom at its most "
                   "favourable (default: a deadline not yet in view costs nothing, what the trace violates still "
                   "counts), or 'weak': windows cut at the prediction's end")
    v.add_argument("--scale", type=float, default=d.scale,
                   help=f"guidance scale lambda: the norm of each guidance step, normalized action units (default {d.scale})")
    v.add_argument("--final-steps", type=int, default=d.final_steps)
    v.add_argument("--final-lr", type=float, default=d.final_lr)
    v.add_argument("--final-keep-best", action="store_true",
                   help="return the final ascent's chunk of highest predicted robustness, not its last step's")
    v.add_argument("--semantics", choices=["exact", "smooth"], default=d.semantics)
    v.add_argument("--antecedents", choices=["guided", "held"], default=d.antecedents,
                   help="an implication's antecedent: guided (the default: guidance may also meet the wish by "
                   "falsifying it) or held (read, not changed: only the consequent is guided; RESULTS.md, 'Vacuity')")
    v.add_argument("--temperature", type=float, default=d.temperature,
                   help=f"of the smooth min/max, in signal scales (default {d.temperature})")
    v.add_argument("--target", choices=["sample", "pred_x0"], default=d.target,
                   help="roll the dynamics over the noisy chunk or the predicted clean chunk (default)")
    v.add_argument("--last-k", type=int, default=d.last_k,
                   help="guide only the last k reverse steps (default 10: on 50 new seeds it matched guiding all 100 "
                   "at a third of the cost; 0 guides every step, as in the paper)")
    v.add_argument("--margin", type=float, default=d.margin,
                   help=f"guide only chunks whose predicted robustness is below this, in signal scales (default {d.margin})")
    v.add_argument("--no-margin", dest="margin", action="store_const", const=None, help="guide every chunk")
    v.add_argument("--no-normalize", dest="normalize", action="store_false",
                   help="count robustness in the formula's own units instead of the signals' scales (and the "
                   "temperature and margin with it)")
    v.add_argument("--no-unit-step", dest="unit_step", action="store_false",
                   help="step along the gradient clipped to norm 1 instead of its direction at norm 1")
    v.add_argument("--no-decline", dest="decline", action="store_false",
                   help="execute the guided chunk even where it predicts no better than the policy's own")
    v.add_argument("--progress-tol", type=float, default=None,
                   help="decline a guided chunk that predicts more than this less of the task's progress (metres at "
                   "the prediction's end; 'diffsim-guide signals' defines it) than the policy's own chunk"
                   + (f" (default {d.progress_tol})" if d.progress_tol is not None else " (default: not compared)"))
    v.add_argument("--progress-keep", type=float, default=d.progress_keep, metavar="SHARE",
                   help="... and keeps at least this share of the progress the policy's own chunk makes over its "
                   f"prediction (default {d.progress_keep})")
    v.add_argument("--no-progress", action="store_true",
                   help="compare only the formula's robustness, not the task's progress")
    v.add_argument("--progress-stall", type=float, default=d.progress_stall, metavar="M",
                   help="... and a guided chunk that gains at most this (metres over its prediction) where the "
                   f"policy's own gains more is a stall, declined (default {d.progress_stall})")
    v.add_argument("--progress-budget", type=float, default=d.progress_budget, metavar="SHARE",
                   help="a guided chunk short of the progress rule still runs where, at the pace it predicts, the way "
                   "left to success takes at most this share of the episode's steps left (a slow wish obeyed while "
                   "there is time; a stall has no pace; default: no budget)")
    v.add_argument("--rank-samples", type=int, default=16)
    v.add_argument("--rank-keeps-task", action="store_true",
                   help="rank-*: rank only the draws that keep the task's progress against the first draw, as guidance "
                   "does (default: every draw, the paper's baseline)")
    v.add_argument("--judge-samples", type=int, default=d.judge_samples, metavar="K",
                   help="guided-A+B: draw K guided chunks, each beside the policy's own from the same noise; B's exact "
                   f"rollout judges all 2K, and the best that keeps the task's progress runs (default {d.judge_samples}: "
                   "the one guided chunk against the policy's own)")
    v.add_argument("--judge-during", choices=["always", "contact"], default=d.judge_during,
                   help="guided-A+B: B judges every guided chunk (default), or only those that start at the task's "
                   "contact (Can: the grasp and the release); A alone guides the rest")
    v.add_argument("--truncate", action="store_true", help="accept formulas longer than the prediction, truncating windows")
    v.add_argument("--sampler", choices=["ddpm", "ddim"], default=None, help="override the checkpoint's sampler")
    v.add_argument("--conflict-after", type=int, default=EvalConfig.conflict_after, metavar="N",
                   help="after N consecutive guided chunks declined for the task's progress the episode stops guiding "
                   "(the policy's own chunks from then on; the table counts those episodes and the step: the "
                   f"conflict shown, the task kept; 0: never; default {EvalConfig.conflict_after})")
    v.add_argument("--guide-during", default="always",
                   help="guide from the first step (default), or only in a phase of the task's (can: 'transport', "
                   "once the can is lifted)")
    v.add_argument("--sim-estimator", choices=["adjoint", "fd", "smooth"], default=None,
                   help="simulator gradient: the engine's reverse mode (mjx; warp with the [warp-diff] extra), central "
                   "differences or smoothing (default: the adjoint where the engine has one, else fd)")
    v.add_argument("--sim-step", type=float, default=1e-2, help="finite-difference step / smoothing sigma, action units")
    v.add_argument("--sim-samples", type=int, default=32, help="antithetic pairs of the smoothing estimator")
    v.add_argument("--sim-threads", type=int, default=2, help="threads stepping the simulator's worlds")
    v.add_argument("--sim-device", help="Warp device of the warp dynamics (cuda:0, cpu; default Warp's)")
    v.add_argument("--sim-prune-parked", action=argparse.BooleanOptionalAction, default=None,
                   help="step the scene without the parked objects' collisions (default: on for the mujoco "
                        "engine, off for warp)")



def add_video_options(v) -> None:
    v.add_argument("--video", type=int, default=0, metavar="K",
                   help="after the run, render the first K seeds of every method into OUT/videos: a clip per episode "
                   "(<method>_seed<seed>.mp4) with the step, phase and the formula's robustness of the executed window "
                   "on each frame, the methods side by side, a strip of transport frames (pip install -e '.[video]'; "
                   "on a CPU machine OSMesa: apt-get install libosmesa6). The episodes are run again for it (in "
                   "the run's lockstep groups) and checked against the run's; the run's timings do not include rendering")
    v.add_argument("--video-every", type=int, default=4, metavar="N",
                   help="a frame every N steps (default 4: a 300-step episode is a 7.5 s clip at 10 fps)")



def check_video_options(args) -> None:
    """``--video K``'s numbers, then the GL backend, before MuJoCo's first import (it reads
    ``MUJOCO_GL`` once)."""
    at_least("--video", args.video, 0)
    at_least("--video-every", args.video_every)
    if args.video > args.episodes:
        raise ValueError(f"--video {args.video}: the run has {args.episodes} episodes a method")
    if getattr(args, "spec_file", None):
        raise ValueError("--video renders one formula's run: give it --spec, not --spec-file")
    from eval.tasks.gl import choose_backend

    choose_backend()
