"""The ``diffsim-guide`` command line: a thin layer over library functions.

    diffsim-guide demos --num 200 --out data/can_multimodal.hdf5 --seed 0
    diffsim-guide train-policy --data data/can_arrays.npz --out checkpoints/policy.pt
    diffsim-guide train-wm --data data/can_arrays.npz --out checkpoints/wm.pt
    diffsim-guide eval --episodes 50 --workers 2 --out runs/eval
    diffsim-guide eval --spec-file eval/tasks/can/specs.toml --methods base guided-learned --out runs/suite
    diffsim-guide signals                     # the task's signals, units and scales

Every command takes --task (default: can; see eval/tasks/). Run ``diffsim-guide COMMAND
--help`` for each command's options. Exit codes: 0 done, 1 some episode failed or is missing,
2 a bad input (nothing was run or written), 130 interrupted.
"""

from __future__ import annotations

from eval import threads

threads.environ()  # before numpy loads (eval/threads.py)

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

from diffsim_guide import jsonio  # noqa: E402


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def _task(args):
    from eval.tasks import get_task

    return get_task(args.task)


# what one command can do on one machine: a count beyond these is a typo, refused before any work
LIMITS = {"--episodes": 100_000, "--states": 10_000, "--full": 10_000, "--first-state": 10_000,
          "--workers": 256, "--lockstep": 1024, "--rank-samples": 4096, "--num": 100_000,
          "--final-steps": 1000, "--sim-samples": 4096, "--threads": 256}


def _at_least(name: str, value: int, low: int = 1) -> None:
    """``value`` in [low, LIMITS[name]] (no upper bound for a name without one), else a one-line error."""
    if value < low:
        raise ValueError(f"{name} must be at least {low}, got {value}")
    high = LIMITS.get(name)
    if high is not None and value > high:
        raise ValueError(f"{name} must be at most {high:,}, got {value:,}")


def _output_file(option: str, path) -> None:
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


def _seed_range(name: str, first: int, count: int, low: int, high: int, what: str, given: int | None = None) -> None:
    """Seeds first .. first + count - 1 inside [low, high): one task's range for ``what``
    (evaluation, rollouts and demonstrations are kept disjoint), else a one-line error.
    ``given``: the option's own value where the seeds are offsets from ``low``."""
    if first < low or first + count > high:
        shown = first if given is None else given
        span = f"[{low:,}, {high:,})" if given is None else f"[0, {high - low:,})"
        raise ValueError(f"{name} {shown:,} with {count:,} episodes leaves the task's {what} seeds {span}")


def _provenance(*paths, **run) -> dict:
    """What a run's setup.json records beside its configuration: the commit, the checkpoints'
    sha256, where it ran (``eval.provenance.environment``) and ``run`` (workers, lockstep)."""
    from diffsim_guide.checkpoint import sha256
    from eval import provenance

    threads.torch_threads(1)  # as the evaluation's processes run, so that the record says what they use
    return {"commit": provenance.commit(), "sha256": {str(p): sha256(p) for p in paths if p and Path(p).is_file()},
            "environment": provenance.environment(), **run}


def cmd_demos(args) -> int:
    task = _task(args)
    _at_least("--num", args.num)
    _at_least("--workers", args.workers)
    out = args.out or task.default_data
    options = task.demo_options(args)
    summary = task.generate_demos(args.num, out, seed=args.seed, workers=args.workers, **options)
    print(json.dumps(summary, indent=2))
    print(f"wrote {out}")
    return 0


def cmd_arrays(args) -> int:
    from eval.tasks.robomimic import export_arrays

    task = _task(args)
    out = args.out or f"runs/{task.name}/arrays.npz"
    if not str(out).endswith(".npz"):
        raise ValueError(f"--out {out}: the arrays are an .npz file; name it so (numpy would write {out}.npz)")
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    export_arrays(args.data or task.default_data, out, task.obs_keys, task.state_layout)
    print(f"wrote {out}")
    return 0


def _training_arrays(path, task, split):
    """(obs, executed actions, states) per episode from a robomimic HDF5 or an exported .npz."""
    from eval.tasks.robomimic import episode_arrays, load_arrays, read_dataset

    if str(path).endswith(".npz"):
        return load_arrays(path, split)
    eps, _ = read_dataset(path, task.state_layout, split=split)
    return episode_arrays(eps, task.obs_keys, task.state_layout)


def _joined(paths, load) -> tuple[list, ...]:
    """``load(path)`` gives a tuple of per-episode lists; the same tuple over every path in turn."""
    parts = [load(path) for path in paths]
    return tuple([x for part in parts for x in part[i]] for i in range(len(parts[0])))


def _training_options(args, sizes: dict) -> None:
    """The training commands' numbers, checked before any data is read: a finite positive
    learning rate, and every size (``sizes``: option -> value or list of values) at least 1."""
    import math

    if not (math.isfinite(args.lr) and args.lr > 0):
        raise ValueError(f"--lr must be a finite number > 0, got {args.lr}")
    if args.lr > 1.0:
        raise ValueError(f"--lr must be at most 1 (AdamW diverges far below that), got {args.lr}")
    for name, value in sizes.items():
        for v in (value if isinstance(value, (list, tuple)) else [value]):
            _at_least(name, v)
    if args.time_limit is not None and not (math.isfinite(args.time_limit) and args.time_limit > 0):
        raise ValueError(f"--time-limit must be a finite number of seconds > 0, got {args.time_limit}")


def cmd_train_policy(args) -> int:
    from diffsim_guide.device import pick_device
    from diffsim_guide.policy import PolicyConfig
    from diffsim_guide.policy.train import TrainConfig, train_policy
    from eval.tasks.robomimic import policy_arrays

    task = _task(args)
    _training_options(args, {"--steps": args.steps, "--batch-size": args.batch_size, "--down-dims": args.down_dims,
                             "--mlp-hidden": args.mlp_hidden, "--mlp-layers": args.mlp_layers,
                             "--inference-steps": args.inference_steps})
    tc = TrainConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                     device=str(pick_device(args.device)), time_limit_s=args.time_limit)
    data = args.data or [task.default_data]
    o, a, clean = _joined(data, lambda path: policy_arrays(path, task.obs_keys, task.state_layout, "train"))
    ov, av, clean_v = _joined(data, lambda path: policy_arrays(path, task.obs_keys, task.state_layout, "valid"))
    if not o:
        raise ValueError(f"{', '.join(map(str, data))}: no training episodes (its train split is empty)")
    cfg = PolicyConfig(obs_keys=task.obs_keys, obs_dim=o[0].shape[1], action_dim=task.action_dim, denoiser=args.denoiser,
                       down_dims=tuple(args.down_dims), mlp_hidden=args.mlp_hidden, mlp_layers=args.mlp_layers,
                       sampler=args.sampler, num_inference_steps=args.inference_steps,
                       horizon=task.prediction_horizon)
    report = train_policy(o, a, ov, av, args.out, cfg, tc, resume=args.resume, train_clean=clean, valid_clean=clean_v,
                          task=task.name)
    print(json.dumps(report, indent=2))
    return 0


def _joined_arrays(paths, task, split):
    """(executed actions, states) per episode, the episodes of every path in turn."""
    return _joined(paths, lambda path: _training_arrays(path, task, split)[1:])


def cmd_train_wm(args) -> int:
    from diffsim_guide.checkpoint import save_trained
    from diffsim_guide.device import pick_device
    from learned_wm import WMTrainConfig, WorldModelConfig, train_world_model

    task = _task(args)
    _training_options(args, {"--hidden": args.hidden, "--layers": args.layers})
    tc = WMTrainConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr, loss=args.loss, seed=args.seed,
                       device=str(pick_device(args.device)), time_limit_s=args.time_limit,
                       contact_weight=args.contact_weight)
    args.horizon = task.prediction_horizon if args.horizon is None else args.horizon
    _at_least("--horizon", args.horizon)
    data = args.data or [task.default_data]
    a, s = _joined_arrays(data, task, "train")
    if not a:
        raise ValueError(f"{', '.join(map(str, data))}: no training episodes (its train split is empty)")
    av, sv = _joined_arrays(data, task, "valid")
    init = None
    if args.init:
        import dataclasses

        from diffsim_guide.checkpoint import load_world_model

        init = load_world_model(args.init, state_dim=task.state_dim, action_dim=task.action_dim)
        cfg = dataclasses.replace(init.config, horizon=args.horizon)
    else:
        cfg = WorldModelConfig(state_dim=task.state_dim, action_dim=task.action_dim, modeled=task.wm_modeled,
                               hidden=args.hidden, layers=args.layers, horizon=args.horizon)
    wm, report, history = train_world_model(s, a, sv, av, cfg, tc, contact=task.contact, init=init)
    report["init"] = args.init
    save_trained(args.out, "world_model", wm, report, history, f"world model ({tc.loss} loss)",
                 extra={"train_config": report["train_config"], "task": task.name})
    print(json.dumps({k: v for k, v in report.items() if k != "train_config"}, indent=2))
    return 0


def cmd_eval_wm(args) -> int:
    from diffsim_guide.checkpoint import load_world_model
    from learned_wm.evaluate import plot_errors, prediction_errors

    task = _task(args)
    for option, where in (("--json", args.json), ("--plot", args.plot)):
        _output_file(option, where)
    a, s = _joined_arrays(args.data or [task.default_data], task, args.split)
    signals = tuple(args.signals or [sig.name for sig in task.signal_table])
    units = {sig.name: sig.unit for sig in task.signal_table}
    unknown = sorted(set(signals) - set(units))
    if unknown:
        raise ValueError(f"unknown signal(s) {unknown}; the {task.name} task has {sorted(units)}")
    reports = {}
    for path in args.wm or [task.default_wm]:
        wm = load_world_model(path, state_dim=task.state_dim, action_dim=task.action_dim)
        reports[path] = prediction_errors(wm, s, a, task.signals, signals, contact=task.contact, windows=args.windows)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(jsonio.dumps(reports, indent=1))
    if args.plot:
        plot_errors(reports, args.plot, tuple((k, units[k], 1.0) for k in signals[:4]))
    for path, r in reports.items():
        print(f"{path}: {r['windows']} windows of {r['horizon']} steps; median (p90) error at step {r['horizon']}:")
        for k in signals:
            print(f"  {k:>16}: {r[k]['median_at_H']:.4g} ({r[k]['p90_at_H']:.4g}) {units[k]}")
    return 0


def _eval_config(args, task, **extra):
    """The EvalConfig of the options shared by ``eval`` and ``rollouts``: every value checked here."""
    from diffsim_guide.types import GuidanceConfig, SimConfig
    from eval.config import EvalConfig

    if args.last_k < 0:
        raise ValueError(f"--last-k must be 0 (every step) or a positive count, got {args.last_k}")
    _at_least("--final-steps", args.final_steps, 0)
    _at_least("--sim-samples", args.sim_samples)
    if args.no_progress and args.progress_tol is not None:
        raise ValueError("--no-progress turns off the progress rule that --progress-tol sets: pass one of them")
    progress_tol = None if args.no_progress else GuidanceConfig.progress_tol if args.progress_tol is None else args.progress_tol
    _at_least("--rank-samples", args.rank_samples)
    _at_least("--judge-samples", args.judge_samples)
    if args.judge_samples > 64:
        raise ValueError(f"--judge-samples {args.judge_samples}: at most 64 (each is two simulator rollouts a chunk)")
    guidance = GuidanceConfig(scale=args.scale, final_steps=args.final_steps, final_lr=args.final_lr,
                              final_keep_best=args.final_keep_best, semantics=args.semantics,
                              temperature=args.temperature, rank_samples=args.rank_samples, target=args.target,
                              last_k=args.last_k or None, truncate=args.truncate, margin=args.margin,
                              normalize=args.normalize, unit_step=args.unit_step, decline=args.decline,
                              progress_tol=progress_tol, progress_keep=args.progress_keep,
                              progress_budget=args.progress_budget, rank_keeps_task=args.rank_keeps_task,
                              anchor=args.anchor, future=args.future, antecedents=args.antecedents,
                              judge_samples=args.judge_samples, judge_during=args.judge_during,
                              frozen_dims=task.frozen_action_dims)
    sim = SimConfig(estimator=args.sim_estimator, step=args.sim_step, samples=args.sim_samples, threads=args.sim_threads,
                    device=args.sim_device, prune_parked=args.sim_prune_parked)
    # paths as Path spells them ('./checkpoints/policy.pt' is 'checkpoints/policy.pt'), so that a resume compares them alike
    norm = lambda p: str(Path(p)) if p else p  # noqa: E731
    return EvalConfig(task=task.name, policy=norm(args.policy or task.default_policy), wm=norm(args.wm or task.default_wm),
                      spec=args.spec or task.default_spec, guidance=guidance, sim=sim, sampler=args.sampler,
                      guide_during=args.guide_during, **extra)


def eval_config(argv: list[str] = ()):
    """(task, EvalConfig) of the command line ``diffsim-guide eval ARGV``: the configuration a
    script runs to get what the command runs (the task's frozen action dimensions included)."""
    args = build_parser().parse_args(["eval", *argv])
    task = _task(args)
    return task, _eval_config(args, task)


def _check_run(task, config, methods: list[str], out: Path, resume: bool) -> None:
    """Everything a run needs, checked before any episode and before anything is written:
    methods and their backends, the checkpoints, the formula against the backends' signals."""
    import stl
    from diffsim_guide.checkpoint import load_policy, load_world_model
    from diffsim_guide.dynamics import available, check_available, make_dynamics
    from diffsim_guide.guidance import check_formula
    from eval.runner import parse_method, split_dynamics

    if len(set(methods)) != len(methods):
        raise ValueError(f"methods repeat: {' '.join(methods)}")
    g = config.guidance
    if g.progress_budget is not None and g.progress_tol is None:
        raise ValueError("--progress-budget relaxes the progress rule, which --no-progress turns off: pass one of them")
    if g.rank_keeps_task and not any(parse_method(m)[0] == "rank" for m in methods):
        raise ValueError(f"--rank-keeps-task acts only on a rank-* method, and none is among {' '.join(methods)}")
    if g.rank_keeps_task and g.progress_tol is None:
        raise ValueError("--rank-keeps-task keeps the progress rule, which --no-progress turns off: pass one of them")
    judging = (config.guidance.judge_samples, config.guidance.judge_during) != (1, "always")
    if judging and not any(split_dynamics(d)[1] for m in methods for d in [parse_method(m)[1]] if d):
        raise ValueError("--judge-samples and --judge-during act only on a guided-A+B method (B judges), "
                         f"and none is among {' '.join(methods)}")
    dyns = sorted({d for m in methods for both in [parse_method(m)[1]] if both for d in split_dynamics(both) if d})
    for d in dyns:
        if d not in available():
            raise ValueError(f"unknown dynamics {d!r} in the methods; available: {', '.join(available())}")
        check_available(d)
    if config.guide_during != "always" and config.guide_during not in task.phases:
        raise ValueError(f"--guide-during must be 'always' or one of {task.phases}")
    policy = load_policy(config.policy, expect={"action_dim": task.action_dim}, task=task.name, **({"sampler": config.sampler} if config.sampler else {}))
    missing = sorted(set(policy.config.obs_keys) - {k for k, _ in task.state_layout} - set(task.obs_keys))
    if missing:
        raise ValueError(f"{config.policy} observes {missing}, which the {task.name} task does not give")
    if "learned" in dyns:  # its shapes against the task's, in one line naming the file
        load_world_model(config.wm, state_dim=task.state_dim, action_dim=task.action_dim, task=task.name)
    # every formula against each backend the methods use, as the sampler will build it (base and rank
    # only: the task's signals over the policy's chunk); a malformed formula, an unknown signal or too
    # long a horizon fails here, before any episode
    backends = [make_dynamics(d, task, wm=config.wm, sim=config.sim) for d in dyns] or [
        _TaskSignals(tuple(s.name for s in task.signal_table), policy.config.horizon)]
    g = config.guidance
    for dynamics in backends:
        horizon = min(g.horizon or dynamics.horizon, dynamics.horizon, policy.config.horizon)
        for text in (config.spec, *config.score):
            own = text == config.spec  # the others are only scored, over windows cut at the span's end
            check_formula(stl.parse(text), dynamics, horizon, g.truncate or g.anchor == "episode" or not own)
    horizon = min(d.horizon for d in backends)
    steps = config.horizon_steps or task.horizon_steps
    for text in (config.spec, *config.score):
        if g.anchor == "episode" and stl.parse(text).bounded_horizon > 100 * (steps + horizon):
            # guidance pads the trace to the formula's windows: a bound far past the episode allocates for nothing
            raise ValueError(f"{text!r} looks {stl.parse(text).bounded_horizon:,} steps ahead of the episode's start; "
                             f"an episode has {steps} steps: bounds up to {100 * (steps + horizon):,} are taken")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    from eval.runner import exists

    if exists(out / "episodes.jsonl") and not resume:
        raise FileExistsError(f"{out / 'episodes.jsonl'} exists: pass --resume to continue it, or choose another --out")


@dataclass(frozen=True)
class _TaskSignals:
    """What a formula is checked against where no dynamics predicts (base, rank): the task's
    signals over the policy's chunk."""

    signals: tuple
    horizon: int


FOLDER_OUTPUTS = ("eval", "rollouts", "compare-gradients")  # the commands whose --out is a folder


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


def _valid_demos(args, task) -> list:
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


def _seeds(args, task) -> list[int]:
    _at_least("--episodes", args.episodes)
    first = task.eval_seed_base if args.first_seed is None else args.first_seed
    _seed_range("--first-seed", first, args.episodes, task.eval_seed_base, task.rollout_seed_base, "evaluation")
    return [first + i for i in range(args.episodes)]


def _video_options(args) -> None:
    """``--video K``'s numbers, then the GL backend, before MuJoCo's first import (it reads
    ``MUJOCO_GL`` once)."""
    _at_least("--video", args.video, 0)
    _at_least("--video-every", args.video_every)
    if args.video > args.episodes:
        raise ValueError(f"--video {args.video}: the run has {args.episodes} episodes a method")
    if getattr(args, "spec_file", None):
        raise ValueError("--video renders one formula's run: give it --spec, not --spec-file")
    from eval import render

    render.choose_backend()


def _video_check(args, task, seeds: list[int]) -> None:
    """One frame rendered from the task's camera and the encoder found, before any episode
    runs: a missing GL library or package is said in one line, not after the run."""
    from eval import render

    render._video_modules()
    env = task.make_env()
    try:
        env.reset(seeds[0])
        model, data = env.model_data()
        camera = render.Camera(model, task.camera)
        camera(data)
        camera.close()
    finally:
        env.close()


def _videos(args, task, config, methods: list[str], seeds: list[int], out: Path, stored: list[dict]) -> None:
    """Render the first ``--video`` seeds of every method into OUT/videos (``eval.render``)."""
    from tqdm import tqdm

    from eval import render

    shown = seeds[: args.video]
    lockstep = getattr(args, "lockstep", 1)  # the run's groups, so that each clip is the run's episode
    groups = [g for g in (seeds[i:i + lockstep] for i in range(0, len(seeds), lockstep)) if set(g) & set(shown)]
    bar = tqdm(total=len(shown) * len(methods), desc="video", unit="clip")

    def progress(clip):
        bar.update(1)
        bar.set_postfix(last=f"{clip['method']} seed {clip['seed']}", ms_frame=clip["ms_per_frame"])

    index = render.render_run(task, config, methods, shown, out / "videos", args.video_every, stored, progress, groups)
    bar.close()
    differ = [f"{c['method']} seed {c['seed']}" for c in index["clips"] if c["matches"] is False]
    print(f"videos in {out / 'videos'}/ ({len(index['clips'])} clips, {len(index['side_by_side'])} side by side, "
          f"{index['ms_per_frame']} ms a frame with MUJOCO_GL={index['backend']}; index.json)")
    if differ:
        print(f"warning: the rendered episode differs from the evaluation's for {', '.join(differ)} (a lockstep "
              "batch's rounding, or another machine): the clip shows its own run", file=sys.stderr)


def cmd_eval(args) -> int:
    from eval.report import markdown_table, summarize, write_report
    from eval.runner import failed_jobs, pending, run_evaluation

    task = _task(args)
    methods = list(args.methods or ["base", "rank-learned", "guided-learned"])
    for d in args.dynamics or []:
        if f"guided-{d}" not in methods:
            methods.append(f"guided-{d}")
    config = _eval_config(args, task)
    seeds = _seeds(args, task)
    _at_least("--workers", args.workers)
    _at_least("--lockstep", args.lockstep)
    out = Path(args.out)
    if args.spec_file:
        return _eval_suite(args, task, config, methods, seeds, out)
    _check_run(task, config, methods, out, args.resume)
    if args.video:
        _video_check(args, task, seeds)
    t0 = time.time()
    ran = pending(out, methods, seeds) > 0  # a resume with nothing left to run rewrites nothing
    episodes = run_evaluation(task, config, methods, seeds, out, workers=args.workers, resume=args.resume,
                              ray_address=args.ray, time_limit=args.time_limit, lockstep=args.lockstep,
                              setup=_provenance(config.policy, config.wm, workers=args.workers, lockstep=args.lockstep))
    mine = [e for e in episodes if e["method"] in methods and e["seed"] in seeds]
    summary = (write_report(mine, task, out, spec=config.spec) if ran else summarize(mine, task, spec=config.spec)) if mine else {}
    if not ran:
        print(f"every episode is already in {out}: nothing ran and nothing was written")
    print(markdown_table(summary, task) if summary else "no episode finished")
    print(f"\nwall time {time.time() - t0:.0f} s; results in {out}/ (summary.json, table.md, episodes.jsonl, plots)")
    if args.video and mine:
        _videos(args, task, config, methods, seeds, out, mine)
    failed = {k: v for k, v in failed_jobs(out / "episodes.jsonl").items() if k[0] in methods and k[1] in seeds}
    if failed:
        print(f"{len(failed)} episodes failed: " + "; ".join(f"{m} seed {s}: {err}" for (m, s), err in list(failed.items())[:5])
              + (" ..." if len(failed) > 5 else "") + " (tracebacks in the log; --resume reruns them)", file=sys.stderr)
        return 1
    unrun = len(methods) * len(seeds) - len(mine)
    if unrun and args.time_limit is not None:  # without a limit every job ran: failures are counted above
        print(f"{unrun} of {len(methods) * len(seeds)} episodes did not run (the time limit): "
              "run the same command with --resume to continue", file=sys.stderr)
        return 1
    return 0


def _eval_suite(args, task, config, methods, seeds, out: Path) -> int:
    """``eval --spec-file``: base once, the other methods once per formula (``eval/suite.py``)."""
    from dataclasses import replace

    from eval.report import write_report
    from eval.runner import failed_jobs, pending, run_evaluation
    from eval.suite import base_config, formula_config, load_suite, run_suite

    if args.spec:
        raise ValueError("--spec and --spec-file exclude each other: put the formula in the suite")
    suite = load_suite(args.spec_file, {s.name for s in task.signal_table}, task.phases)
    if "base" in methods:  # base is only scored: it runs whatever the formulas' horizons
        cfg = base_config(config, suite)
        _check_run(task, replace(cfg, guidance=replace(cfg.guidance, truncate=True)), ["base"], out / "base", args.resume)
    for s in suite:
        _check_run(task, formula_config(config, s), [m for m in methods if m != "base"], out / s.name, args.resume)
    failed = {}

    def run(cfg, ms, run_out):
        ran = pending(run_out, ms, seeds) > 0  # a folder with nothing left to run is not rewritten
        eps = run_evaluation(task, cfg, ms, seeds, run_out, workers=args.workers, resume=args.resume,
                             ray_address=args.ray, time_limit=args.time_limit, lockstep=args.lockstep,
                             setup=_provenance(cfg.policy, cfg.wm, workers=args.workers, lockstep=args.lockstep))
        mine = [e for e in eps if e["seed"] in seeds]  # every method of the folder: a later one joins the table
        if mine and ran:
            write_report(mine, task, run_out, spec=cfg.spec)
        failed.update({(run_out.name, *k): v for k, v in failed_jobs(run_out / "episodes.jsonl").items() if k[0] in ms})
        return mine

    t0 = time.time()
    name = Path(args.spec_file).stem
    from diffsim_guide.checkpoint import load_policy

    horizon = load_policy(config.policy).config.horizon  # the receding reading's window
    run_suite(task, config, suite, methods, seeds, out, run, horizon, name=name)
    print((out / f"{name}.md").read_text())
    print(f"wall time {time.time() - t0:.0f} s; results in {out}/ ({name}.md, {name}.json, one folder per formula)")
    if failed:
        print(f"{len(failed)} episodes failed (--resume reruns them): "
              + "; ".join(f"{r}/{m} seed {s}: {err}" for (r, m, s), err in list(failed.items())[:5]), file=sys.stderr)
        return 1
    return 0


def cmd_rollouts(args) -> int:
    from eval.rollouts import collect

    task = _task(args)
    _at_least("--episodes", args.episodes)
    _at_least("--workers", args.workers)
    _seed_range("--first-seed", task.rollout_seed_base + args.first_seed, args.episodes, task.rollout_seed_base,
                2 * task.rollout_seed_base - task.eval_seed_base, "rollout", given=args.first_seed)
    config = _eval_config(args, task, action_noise=args.action_noise)
    out = Path(args.out or f"runs/{task.name}/rollouts")
    _check_run(task, config, list(args.methods), out, args.resume)
    seeds = [task.rollout_seed_base + args.first_seed + i for i in range(args.episodes)]
    if args.video:
        _video_check(args, task, seeds)
    summary = collect(task, config, args.methods, args.episodes, out, workers=args.workers, resume=args.resume,
                      successful_only=args.successful_only, first=args.first_seed, setup=_provenance(config.policy, config.wm, workers=args.workers))
    print(json.dumps(summary, indent=2))
    print(f"wrote {summary['path']}: train a world model on it with "
          f"'diffsim-guide train-wm --task {task.name} --data <the task's arrays, e.g. data/{task.name}_arrays.npz> "
          f"{summary['path']}'")
    if args.video:
        from dataclasses import replace

        from eval.runner import read_episodes

        _videos(args, task, replace(config, record=True), list(args.methods), seeds, out, read_episodes(out / "episodes.jsonl"))
    return 0 if summary["episodes"] == len(args.methods) * args.episodes or args.successful_only else 1


def cmd_convert_checkpoint(args) -> int:
    from diffsim_guide.checkpoint import convert

    if not args.trust:
        raise ValueError("converting unpickles the whole file, which can run code it holds: "
                         "pass --trust if you know where it comes from")
    info = convert(args.checkpoint, args.out)
    print(f"wrote {args.out}: a {info['kind']} checkpoint of plain data ({', '.join(info['keys'])})")
    return 0


def cmd_check_sim(args) -> int:
    from diffsim_guide.dynamics import check_available
    from eval.fidelity import compare_cases, demo_starts, load_cases, record_cases, save_cases

    task = _task(args)
    _at_least("--states", args.states)
    _at_least("--threads", args.threads)
    _output_file("--json", args.json)
    _output_file("--save-cases", args.save_cases)
    if not args.no_engine:
        check_available(args.engine)  # before minutes of recording
    if args.cases:  # recorded elsewhere: no robosuite needed here
        cases = load_cases(args.cases)
    else:
        h = task.prediction_horizon
        cases = record_cases(task, demo_starts(_valid_demos(args, task), args.states, h, args.seed), h, seed=args.seed)
    if args.save_cases:
        save_cases(args.save_cases, cases)
        print(f"wrote {len(cases)} cases to {args.save_cases}")
        if args.no_engine:
            return 0
    options = {"device": args.device} if args.engine == "warp" and args.device else {}
    report = compare_cases(task, cases, engine=args.engine, threads=args.threads, engine_options=options)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(jsonio.dumps(report, indent=1))
    keys = ("engine", "states", "max", "floor_max", "median", "p90", "floor_median", "fraction_within_1e-4",
            "fraction_within_1e-3", "reproducible", "beyond_floors", "robosuite_s_per_chunk", "engine_s_per_chunk")
    print(json.dumps({k: report[k] for k in keys}, indent=1))
    return 0


def cmd_compare_gradients(args) -> int:
    import math

    from diffsim_guide.checkpoint import load_policy
    from diffsim_guide.types import SimConfig
    from eval.compare_gradients import compare, write_report
    from eval.config import EvalConfig

    task = _task(args)
    _at_least("--states", args.states)
    _at_least("--full", args.full, 0)
    _at_least("--first-state", args.first_state, 0)
    _at_least("--threads", args.threads)
    if not all(math.isfinite(h) and h > 0 for h in args.steps):
        raise ValueError(f"--steps must be finite numbers > 0 (finite-difference steps), got {args.steps}")
    if args.full > args.states or args.first_state >= args.states:
        raise ValueError(f"--full ({args.full}) and --first-state ({args.first_state}) must be below --states ({args.states})")
    if args.report_only:  # the rows there (of one run, or of processes' ranges concatenated), as they are
        return _gradient_report(Path(args.out))
    eps = _valid_demos(args, task)
    config = EvalConfig(task=task.name, policy=args.policy or task.default_policy, wm=args.wm or task.default_wm,
                        spec=args.spec or task.default_spec, sim=SimConfig(threads=args.threads))
    policy = load_policy(config.policy, expect={"action_dim": task.action_dim})
    if args.autodiff:
        from diffsim_guide.dynamics import check_available

        check_available(args.autodiff)  # before minutes of work
    out = Path(args.out)
    rows = out / "rows.jsonl"
    if rows.exists() and not args.resume:
        raise FileExistsError(f"{rows} exists: pass --resume to continue it, or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    if args.per_phase is not None:
        _at_least("--per-phase", args.per_phase)
    request = {"spec": config.spec, "states": args.states, "full": args.full, "per_phase": args.per_phase, "steps": list(args.steps), "seed": args.seed,
               "autodiff": args.autodiff, "policy": config.policy, "wm": config.wm,
               "draws": "t in [2, the demonstration's end)", "phases": list(task.comparison_phases)}
    if args.resume and (out / "request.json").exists():
        old = json.loads((out / "request.json").read_text())
        changed = sorted(k for k in request if old.get(k) != request[k] and k != "states")
        if changed:
            raise ValueError(f"--resume with other settings than {out / 'request.json'}: {', '.join(changed)}")
    sim_rows = None
    if args.sim_from:
        from eval.compare_gradients import _read_rows

        other = Path(args.sim_from)
        if not (other / "request.json").exists():
            raise FileNotFoundError(f"--sim-from {other}: no request.json there (a compare-gradients --out)")
        theirs = json.loads((other / "request.json").read_text())
        differ = sorted(k for k in request if k not in ("wm", "states") and theirs.get(k) != request[k])
        if differ:
            raise ValueError(f"--sim-from {other} compared other states or estimators: {', '.join(differ)} differ")
        sim_rows = _read_rows(other / "rows.jsonl")
    (out / "request.json").write_text(json.dumps(request, indent=1))
    report = compare(task, policy, config, eps, args.states, args.full, steps=tuple(args.steps), seed=args.seed,
                     autodiff=args.autodiff, rows_file=rows, first_state=args.first_state, per_phase=args.per_phase,
                     sim_rows=sim_rows)
    write_report(report, args.out)
    print((Path(args.out) / "gradients.md").read_text())
    return 0


def _gradient_report(out: Path) -> int:
    from eval.compare_gradients import read_rows, write_report

    rows_file, request = out / "rows.jsonl", out / "request.json"
    if not rows_file.exists() or not request.exists():
        raise FileNotFoundError(f"--report-only reads {rows_file} and {request}: run compare-gradients with --out {out} first")
    req = json.loads(request.read_text())
    rows = read_rows(rows_file)
    if not rows:
        raise ValueError(f"{rows_file} holds no rows")
    full = sum(any(k.startswith("fd_") for k in r) for r in rows)
    write_report({"spec": req["spec"], "states": len(rows), "full": full, "steps": req["steps"], "h_dir": 1e-2,
                  "autodiff": req["autodiff"], "wall_s": float("nan"), "rows": rows}, out)
    print((out / "gradients.md").read_text())
    return 0


def cmd_report(args) -> int:
    from eval.report import markdown_table, rebuild_report

    runs = [Path(r) for r in args.runs]
    if len({r.resolve() for r in runs}) != len(runs):
        raise ValueError("the same run is named twice")
    if args.out and len(runs) > 1:
        outs = [Path(args.out) / r.resolve().name for r in runs]
    else:
        outs = [Path(args.out) if args.out else Path("runs/report") / r.resolve().name for r in runs]
    if len(set(outs)) != len(outs):
        raise ValueError("two runs share a folder name: report them one at a time with --out")
    for run, out in zip(runs, outs):
        summary, task = rebuild_report(run, out)
        print(f"{run}:\n{markdown_table(summary, task)}\nwrote {out}/ (summary.json, table.md, table.csv, plots)\n")
    return 0


def cmd_signals(args) -> int:
    task = _task(args)
    print("| signal | unit | typical scale | definition |\n|---|---|---|---|")
    for s in task.signal_table:
        print(f"| {s.name} | {s.unit} | {s.scale:.4g} | {s.definition} |")
    print(f"\ndefault formula of the {task.name} task: {task.default_spec}")
    print(f"the task's progress (do-no-harm's --progress-tol compares it, in m): {task.progress_definition}")
    return 0


def _add_run_options(v) -> None:
    """Checkpoints, formula, guidance and simulator options of ``eval`` and ``rollouts``; the
    defaults are ``GuidanceConfig``'s and ``SimConfig``'s."""
    from diffsim_guide.types import GuidanceConfig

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


def _add_video_options(v) -> None:
    v.add_argument("--video", type=int, default=0, metavar="K",
                   help="after the run, render the first K seeds of every method into OUT/videos: a clip per episode "
                   "(<method>_seed<seed>.mp4) with the step, phase and the formula's robustness of the executed window "
                   "on each frame, the methods side by side, a strip of transport frames (pip install -e '.[video]'; "
                   "on a CPU machine OSMesa: apt-get install libosmesa6). The episodes are run again for it (in "
                   "the run's lockstep groups) and checked against the run's; the run's timings do not include rendering")
    v.add_argument("--video-every", type=int, default=4, metavar="N",
                   help="a frame every N steps (default 4: a 300-step episode is a 7.5 s clip at 10 fps)")


def build_parser(demo_task: str | None = None) -> argparse.ArgumentParser:
    """The command line; ``demo_task`` names the task whose demonstrator's options ``demos`` takes
    (None: none, and no task is imported: only a ``demos`` command line needs them)."""
    from eval.tasks import DEFAULT, names
    from eval.tasks import get_task as _get_task

    p = argparse.ArgumentParser(prog="diffsim-guide", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub = p.add_subparsers(dest="command", required=True)

    demo_task = _get_task(demo_task) if demo_task else None
    demo_name = demo_task.name if demo_task else "a"
    d = sub.add_parser("demos", help="generate a task's scripted multimodal demonstrations (robomimic HDF5)",
                       description="Record a task's scripted demonstrations with behaviour modes; failed attempts are "
                       f"discarded and counted. The options below the general ones are the {demo_name} task's "
                       "demonstrator's (demos --task NAME --help shows another task's).")
    d.add_argument("--num", type=int, default=200, help="successful demonstrations to keep (default 200)")
    d.add_argument("--out", help="output HDF5 (default: the task's" + (f", {demo_task.default_data})" if demo_task else ")"))
    d.add_argument("--seed", type=int, default=0, help="seed of the attempt sequence (default 0)")
    d.add_argument("--workers", type=int, default=1, help="parallel processes (the result does not depend on it)")
    if demo_task:
        demo_task.add_demo_arguments(d.add_argument_group(f"the {demo_task.name} task's demonstrator"))
    d.set_defaults(func=cmd_demos)

    x = sub.add_parser("arrays", help="export a dataset's training arrays as .npz (trains without h5py or robosuite)")
    x.add_argument("--data", help="robomimic HDF5 (default: the task's)")
    x.add_argument("--out", help="the .npz to write (default: runs/TASK/arrays.npz)")
    x.set_defaults(func=cmd_arrays)

    t = sub.add_parser("train-policy", help="train the action-only diffusion policy",
                       description="Train the diffusion policy (obs horizon 2, the task's prediction horizon (16 for Can), DDPM-100, EMA, AdamW, "
                       "cosine schedule). Writes OUT (EMA weights with config and normalizer), OUT.last.pt (resume), "
                       "OUT.loss.png and OUT.train.json.")
    t.add_argument("--data", nargs="+",
                   help="robomimic HDF5 or exported .npz, one or more (joined); windows whose executed steps "
                   "were perturbed (demos --noise-pos) are left out")
    t.add_argument("--out", required=True, help="the checkpoint to write (beside it: .last.pt, .loss.png, .train.json)")
    t.add_argument("--steps", type=int, default=20000)
    t.add_argument("--batch-size", type=int, default=256)
    t.add_argument("--lr", type=float, default=1e-4)
    t.add_argument("--denoiser", choices=["unet", "mlp"], default="unet")
    t.add_argument("--down-dims", type=int, nargs="+", default=[48, 96, 192], help="U-Net channel widths")
    t.add_argument("--mlp-hidden", type=int, default=512)
    t.add_argument("--mlp-layers", type=int, default=4)
    t.add_argument("--sampler", choices=["ddpm", "ddim"], default="ddpm",
                   help="the sampler saved with the checkpoint (eval --sampler overrides it): DDPM-100 or DDIM")
    t.add_argument("--inference-steps", type=int, default=16, help="DDIM inference steps")
    t.add_argument("--device", default="auto", help="auto (cuda if available), cpu or cuda")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--resume", action="store_true", help="continue from OUT.last.pt")
    t.add_argument("--time-limit", type=float, metavar="SECONDS",
                   help="stop after this much wall time and save what was trained (the cosine schedule still spans --steps)")
    t.set_defaults(func=cmd_train_policy)

    w = sub.add_parser("train-wm", help="train the MLP world model (multi-step rollout loss)",
                       description="Train s_{t+1} = f(s_t, a_t) with a rollout loss over the task's prediction horizon (16 steps; or --loss one-step, the baseline).")
    w.add_argument("--data", nargs="+",
                   help="one or more datasets (HDF5 or .npz), joined: demonstrations and rollouts of the policy")
    w.add_argument("--out", required=True, help="the checkpoint to write (beside it: .loss.png, .train.json)")
    w.add_argument("--loss", choices=["rollout", "one-step"], default="rollout")
    w.add_argument("--horizon", type=int, default=None, help="steps of the rollout loss (default: the task's prediction horizon, 16 for Can)")
    w.add_argument("--hidden", type=int, default=512)
    w.add_argument("--layers", type=int, default=4)
    w.add_argument("--steps", type=int, default=20000)
    w.add_argument("--batch-size", type=int, default=256)
    w.add_argument("--lr", type=float, default=1e-3)
    w.add_argument("--device", default="auto")
    w.add_argument("--time-limit", type=float, metavar="SECONDS",
                   help="stop after this much wall time and save what was trained (the cosine schedule still spans --steps)")
    w.add_argument("--init", metavar="CHECKPOINT",
                   help="fine-tune this world model (its size and normalizer; --hidden and --layers are ignored) instead "
                   "of training a new one")
    w.add_argument("--contact-weight", type=float, default=1.0, metavar="K",
                   help="draw the windows in which the hand touches the object (the task's contact: can, within 5 cm of "
                   "the can) K times as often as the others (default 1: uniformly)")
    w.add_argument("--seed", type=int, default=0)
    w.set_defaults(func=cmd_train_wm)

    e = sub.add_parser("eval-wm", help="open-loop prediction errors of world models on held-out demonstrations")
    e.add_argument("--data", nargs="+", help="one or more datasets, joined (default: the task's)")
    e.add_argument("--wm", nargs="+", help="one or more checkpoints, compared side by side (default: the task's shipped one)")
    e.add_argument("--signals", nargs="+", help="signals whose errors to report (default: all of the task's)")
    e.add_argument("--windows", choices=["all", "contact", "no-contact"], default="all",
                   help="every window, or only those with (without) a state of contact: the task's grasp and release "
                   "(train-wm --contact-weight)")
    e.add_argument("--split", default="valid", choices=["train", "valid"])
    e.add_argument("--json", help="write the errors per step here")
    e.add_argument("--plot", help="write error-against-step plot here (PNG)")
    e.set_defaults(func=cmd_eval_wm)

    v = sub.add_parser("convert-checkpoint", help="rewrite a trusted checkpoint that holds Python objects as plain data",
                       description="Checkpoints are read as plain data only (torch.load(weights_only=True)), so that "
                       "loading a file never runs code from it. A checkpoint written by an older version, or by other code, "
                       "may hold Python objects (numpy arrays, classes) and is then refused. This command unpickles it in "
                       "full, which can run code it holds, so it asks for --trust, and writes a plain copy to --out.")
    v.add_argument("checkpoint", help="the checkpoint to convert (kept as it is)")
    v.add_argument("--out", required=True, help="the plain checkpoint to write")
    v.add_argument("--trust", action="store_true", help="you trust the file: it is unpickled, which may run its code")
    v.set_defaults(func=cmd_convert_checkpoint)

    c = sub.add_parser("check-sim", help="fidelity of the simulator backend against robosuite's env.step",
                       description="From recorded demonstration states, apply random chunks of the task's prediction horizon (16 steps) with robosuite and "
                       "with the engine; report the largest position and rotation deviations per step.")
    c.add_argument("--engine", default="mujoco", help="a simulator backend: mujoco (default), warp or mjx")
    c.add_argument("--states", type=int, default=100)
    c.add_argument("--data", help="robomimic HDF5 of the demonstrations, for their seeds and actions (default: the task's; "
                   "on a clean clone the shipped validation demonstrations, e.g. data/can_valid.hdf5, which give the same starts)")
    c.add_argument("--json")
    c.add_argument("--threads", type=int, default=1, help="threads of the mujoco engine")
    c.add_argument("--device", help="Warp device of the warp engine (cuda:0, cpu; default Warp's)")
    c.add_argument("--save-cases", metavar="FILE", help="also save robosuite's side (states, chunks, its trajectories) as plain data (.npz)")
    c.add_argument("--no-engine", action="store_true", help="with --save-cases: record only, roll no engine")
    c.add_argument("--cases", metavar="FILE", help="check against cases saved with --save-cases (robosuite not needed)")
    c.add_argument("--seed", type=int, default=0)
    c.set_defaults(func=cmd_check_sim)

    g = sub.add_parser("compare-gradients", help="learned against simulated guidance gradients, state by state",
                       description="For demonstration states and the policy's chunk at each: cosine, sign agreement and norm "
                       "ratio of the learned model's gradient against the simulator's (finite differences at several steps, "
                       "and the smoothed estimator), by phase; and the cheap directional check for every state.")
    g.add_argument("--states", type=int, default=100, help="states for the cheap directional check")
    g.add_argument("--full", type=int, default=20, help="of which this many get full simulator gradients")
    g.add_argument("--steps", type=float, nargs="+", default=[1e-3, 1e-2, 5e-2], help="finite-difference steps (action units)")
    g.add_argument("--spec", help="the formula (default: the task's)")
    g.add_argument("--data", help="robomimic HDF5 of the demonstrations (default: the task's; on a clean clone the shipped "
                   "validation demonstrations, e.g. data/can_valid.hdf5)")
    g.add_argument("--policy", help="default: the task's shipped policy")
    g.add_argument("--wm", help="default: the task's shipped world model")
    g.add_argument("--threads", type=int, default=2)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--autodiff", metavar="BACKEND",
                   help="a third column: the gradient by reverse mode through a backend with an adjoint (mjx, the "
                   "[mjx] extra; minutes a gradient on a CPU), against the learned one and each finite-difference step, "
                   "with the directional check for every estimator")
    g.add_argument("--resume", action="store_true", help="keep the rows of OUT/rows.jsonl and compute only the others")
    g.add_argument("--report-only", action="store_true",
                   help="write the report of the rows in OUT/rows.jsonl as they are (a run in progress, or the ranges "
                   "of --first-state processes concatenated), computing nothing")
    g.add_argument("--per-phase", type=int, metavar="N",
                   help="compare in full only while the state's phase (the task's phase_of: can's free, approach, grasp, "
                   "transport, release) has fewer than N rows, of --states draws: the grasp's and the release's are rare")
    g.add_argument("--sim-from", metavar="DIR",
                   help="take the simulator's gradients from the rows of a comparison of the same states with another "
                   "--wm (the same --seed, --spec, --steps, --per-phase), estimating only the states it lacks: world "
                   "models side by side at the learned model's cost")
    g.add_argument("--first-state", type=int, default=0,
                   help="skip the states before this one (the same states as a whole run): split a long comparison "
                   "over processes, each with its own --out; concatenate their rows.jsonl into one OUT and --resume")
    g.add_argument("--out", default="runs/gradients")
    g.set_defaults(func=cmd_compare_gradients)

    v = sub.add_parser("eval", help="the main job: base, sample-and-rank and guidance over evaluation episodes",
                       description="Run the methods in the real robosuite environment on fixed evaluation seeds "
                       "(disjoint from the demonstrations') and print the paper's table, each run scored by its own "
                       "formula (the receding and episode readings, README 'Scoring'). Example:\n"
                       "  diffsim-guide eval --episodes 50 --workers 2 --out runs/eval\n"
                       "  diffsim-guide eval --spec 'G(can_rzz > cos(5deg))' --methods base guided-learned\n"
                       "  diffsim-guide eval --spec 'F[0,280](can_bin_dist < 0)' --anchor episode\n"
                       "  diffsim-guide eval --spec-file eval/tasks/can/specs.toml --methods base guided-learned",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    v.add_argument("--episodes", type=int, default=50)
    v.add_argument("--first-seed", type=int, metavar="S",
                   help="episodes use seeds S, S+1, ... (default: the task's fixed evaluation seeds; tune on one set, "
                   "report on another)")
    v.add_argument("--methods", nargs="+", help="base, rank-<dynamics>, guided-<dynamics> (default: base rank-learned guided-learned)")
    v.add_argument("--dynamics", nargs="+", help="add a guided row per simulator backend (mujoco, warp)")
    v.add_argument("--spec-file", metavar="TOML",
                   help="a formula suite (eval/tasks/can/specs.toml): base runs once, every other method once per "
                   "formula, every episode is scored against every formula; writes OUT/<file's stem>.md")
    _add_run_options(v)
    v.add_argument("--workers", type=int, default=1,
                   help="parallel processes on this machine (with --ray: Ray actors; the result does not depend on it)")
    v.add_argument("--lockstep", type=int, default=1, metavar="B",
                   help="B episodes of a method advance together in each process: their chunks are sampled in one "
                   "batch (one denoiser call per reverse step, one dynamics call per gradient). A seed gives the same "
                   "episode whatever B is, up to the batch's rounding (contact can amplify it). Default 1")
    v.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the episodes as Ray actors (pip install -e '.[ray]'): no ADDRESS starts Ray here, 'auto' "
                   "joins the running cluster, or ray://host:port; every node needs this checkout and its checkpoints")
    v.add_argument("--out", default="runs/eval")
    v.add_argument("--resume", action="store_true", help="continue OUT/episodes.jsonl")
    _add_video_options(v)
    v.add_argument("--time-limit", type=_positive_float, metavar="SECONDS",
                   help="start no episode after SECONDS (those running finish); the table covers the finished "
                   "episodes, and --resume continues. Episodes start in seed order, method by method")
    v.set_defaults(func=cmd_eval)

    r = sub.add_parser("rollouts", help="record the policy's own episodes as world-model training data",
                       description="Run the policy (base and guided, with noise on the executed arm actions) on seeds "
                       "disjoint from the demonstrations' and the evaluation's, and write the state vectors and "
                       "executed actions as OUT/rollouts.npz (train/valid split by seed). A world model trained on "
                       "demonstrations and rollouts has seen the policy's own grasps. Example:\n"
                       "  diffsim-guide rollouts --methods base guided-learned --episodes 100 --action-noise 0.1 "
                       "--last-k 1 --final-steps 1 --workers 2 --out data/rollouts\n"
                       "  diffsim-guide train-wm --data data/can_arrays.npz data/rollouts/rollouts.npz --out checkpoints/wm.pt",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("--methods", nargs="+", default=["base", "guided-learned"], help="methods whose episodes to record")
    r.add_argument("--episodes", type=int, default=100, help="seeds per method (the methods share them)")
    r.add_argument("--first-seed", type=int, default=0, help="index of the first rollout seed (a new round: new scenes)")
    r.add_argument("--action-noise", type=float, default=0.1, help="std of Gaussian noise on executed arm actions")
    r.add_argument("--successful-only", action="store_true",
                   help="keep only successful episodes (OUT/rollouts_successful.npz); with --resume, re-exports a finished run")
    _add_run_options(r)
    r.add_argument("--workers", type=int, default=1)
    r.add_argument("--out", help="the folder to write (default: runs/TASK/rollouts)")
    r.add_argument("--resume", action="store_true", help="continue OUT/episodes.jsonl")
    _add_video_options(r)
    r.set_defaults(func=cmd_rollouts)
    n = sub.add_parser("signals", help="the task's signals: unit, typical scale, definition")
    n.set_defaults(func=cmd_signals)
    o = sub.add_parser("report", help="a finished run's tables and plots, rebuilt from its episodes",
                       description="Rebuild the tables (table.md, table.csv, summary.json) and the plots of finished "
                                   "runs from what each keeps, setup.json and episodes.jsonl(.gz), with the run's own "
                                   "task and formula. Committed runs keep their episodes, not their figures: "
                                   "diffsim-guide report results/eval draws them in runs/report/eval.")
    o.add_argument("runs", nargs="+", help="run folders (an eval --out, or a suite's formula folder)")
    o.add_argument("--out", help="where to write (default: runs/report/RUN for each run's folder name; "
                                 "with one run, the folder itself)")
    o.set_defaults(func=cmd_report)

    for name, q in sub.choices.items():  # every command runs on one task (a report: the run's own)
        if name == "report":
            continue
        q.add_argument("--task", default=DEFAULT, choices=names(), help=f"the task (default {DEFAULT}; see eval/tasks/)")
    return p


def threading_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _interrupt(signum, frame):
    raise KeyboardInterrupt  # SIGTERM as SIGINT: the worker pools close, the episodes written stay


def _demo_task(argv) -> str | None:
    """The task a ``demos`` command line names (its demonstrator's options are parsed with it;
    the default task's when it names none or one argparse will refuse); None for another command."""
    from eval.tasks import DEFAULT, names

    argv = list(argv)
    if not argv or argv[0] != "demos":
        return None
    for i, a in enumerate(argv):
        name = argv[i + 1] if a == "--task" and i + 1 < len(argv) else a.split("=", 1)[1] if a.startswith("--task=") else None
        if name is not None:
            return name if name in names() else DEFAULT
    return DEFAULT


def main(argv=None) -> int:
    import signal

    from diffsim_guide.types import SetupError

    if threading_main():
        signal.signal(signal.SIGTERM, _interrupt)
    parser = build_parser(_demo_task(sys.argv[1:] if argv is None else argv))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        if getattr(args, "video", 0):
            _video_options(args)
        if getattr(args, "out", None) == "" or (getattr(args, "out", None) or "").strip() != (getattr(args, "out", None) or ""):
            raise ValueError(f"--out {args.out!r}: give a path (an empty one would write into the current folder)")
        if getattr(args, "spec", None) is not None and not args.spec.strip():
            raise ValueError("--spec is empty: give a formula, or leave the option out for the task's default")
        if getattr(args, "out", None):
            check_out(Path(args.out), folder=args.command in FOLDER_OUTPUTS)
        return args.func(args)
    except (ValueError, OSError, SetupError) as e:  # OSError: a missing, unreadable or misplaced file
        print(f"diffsim-guide {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a failure during the work, or a bug: not the user's input
        where = _keep_traceback(args)
        print(f"diffsim-guide {args.command}: failed: {type(e).__name__}: {e} (the traceback: {where}; what was "
              "written is kept, and a resumable command continues with --resume)", file=sys.stderr)
        return 1


def _keep_traceback(args) -> Path:
    """The current exception's traceback in the run's folder (``OUT/error.txt``) where the command
    writes one, else in ``runs/errors/``; returns the file."""
    import traceback

    out = getattr(args, "out", None)
    if out and args.command in FOLDER_OUTPUTS and Path(out).is_dir():
        where = Path(out) / "error.txt"
    else:
        where = Path("runs/errors") / f"{args.command}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.txt"
    try:
        where.parent.mkdir(parents=True, exist_ok=True)
        where.write_text(f"diffsim-guide {' '.join(sys.argv[1:])}\n\n{traceback.format_exc()}")
    except OSError:
        traceback.print_exc()
        return Path("(stderr: it could not be written)")
    return where


if __name__ == "__main__":
    sys.exit(main())
