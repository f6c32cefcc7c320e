"""The evaluation commands: eval (one formula, or a suite of them, with videos) and rollouts."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from eval.commands.common import at_least, config_from_args, eval_seeds, obs_width, provenance, seed_range, task_of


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
    width = obs_width(task, policy.config.obs_keys)
    if width is not None and width != policy.config.obs_dim:
        raise ValueError(f"{config.policy} observes {policy.config.obs_dim} numbers, the {task.name} task's "
                         f"{', '.join(policy.config.obs_keys)} are {width}: a checkpoint of another task? "
                         f"Give a {task.name} policy (--policy) or that task (--task)")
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
    from eval.store import exists

    if exists(out / "episodes.jsonl") and not resume:
        raise FileExistsError(f"{out / 'episodes.jsonl'} exists: pass --resume to continue it, or choose another --out")



@dataclass(frozen=True)
class _TaskSignals:
    """What a formula is checked against where no dynamics predicts (base, rank): the task's
    signals over the policy's chunk."""

    signals: tuple
    horizon: int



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
    from eval.runner import run_evaluation
    from eval.store import failed_jobs, pending

    task = task_of(args)
    methods = list(args.methods or ["base", "rank-learned", "guided-learned"])
    for d in args.dynamics or []:
        if f"guided-{d}" not in methods:
            methods.append(f"guided-{d}")
    config = config_from_args(args, task)
    seeds = eval_seeds(args, task)
    at_least("--workers", args.workers)
    at_least("--lockstep", args.lockstep)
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
                              setup=provenance(config.policy, config.wm, workers=args.workers, lockstep=args.lockstep))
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
    from eval.runner import run_evaluation
    from eval.store import failed_jobs, pending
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
                             setup=provenance(cfg.policy, cfg.wm, workers=args.workers, lockstep=args.lockstep))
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

    task = task_of(args)
    at_least("--episodes", args.episodes)
    at_least("--workers", args.workers)
    seed_range("--first-seed", task.rollout_seed_base + args.first_seed, args.episodes, task.rollout_seed_base,
                2 * task.rollout_seed_base - task.eval_seed_base, "rollout", given=args.first_seed)
    config = config_from_args(args, task, action_noise=args.action_noise)
    out = Path(args.out or f"runs/{task.name}/rollouts")
    _check_run(task, config, list(args.methods), out, args.resume)
    seeds = [task.rollout_seed_base + args.first_seed + i for i in range(args.episodes)]
    if args.video:
        _video_check(args, task, seeds)
    summary = collect(task, config, args.methods, args.episodes, out, workers=args.workers, resume=args.resume,
                      successful_only=args.successful_only, first=args.first_seed, setup=provenance(config.policy, config.wm, workers=args.workers))
    print(json.dumps(summary, indent=2))
    print(f"wrote {summary['path']}: train a world model on it with "
          f"'diffsim-guide train-wm --task {task.name} --data <the task's arrays, e.g. data/{task.name}_arrays.npz> "
          f"{summary['path']}'")
    if args.video:
        from dataclasses import replace

        from eval.store import read_episodes

        _videos(args, task, replace(config, record=True), list(args.methods), seeds, out, read_episodes(out / "episodes.jsonl"))
    return 0 if summary["episodes"] == len(args.methods) * args.episodes or args.successful_only else 1
