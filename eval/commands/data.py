"""The data and training commands: demos, arrays, train-policy, train-wm, eval-wm, convert-checkpoint."""

from __future__ import annotations

import json
from pathlib import Path

from diffsim_guide import jsonio
from eval.commands.common import at_least, obs_width, output_file, task_of


def cmd_demos(args) -> int:
    task = task_of(args)
    at_least("--num", args.num)
    at_least("--workers", args.workers)
    out = args.out or task.default_data
    options = task.demo_options(args)
    summary = task.generate_demos(args.num, out, seed=args.seed, workers=args.workers, **options)
    print(json.dumps(summary, indent=2))
    print(f"wrote {out}")
    return 0



def cmd_arrays(args) -> int:
    from eval.tasks.robomimic import export_arrays

    task = task_of(args)
    out = args.out or f"runs/{task.name}/arrays.npz"
    if not str(out).endswith(".npz"):
        raise ValueError(f"--out {out}: the arrays are an .npz file; name it so (numpy would write {out}.npz)")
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
            at_least(name, v)
    if args.time_limit is not None and not (math.isfinite(args.time_limit) and args.time_limit > 0):
        raise ValueError(f"--time-limit must be a finite number of seconds > 0, got {args.time_limit}")



def cmd_train_policy(args) -> int:
    from diffsim_guide.device import pick_device
    from diffsim_guide.policy import PolicyConfig
    from diffsim_guide.policy.train import TrainConfig, train_policy
    from eval.tasks.robomimic import policy_arrays

    task = task_of(args)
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
    fits_task(data, task, {"observations": (o + ov, obs_width(task, task.obs_keys)),
                           "actions": (a + av, task.action_dim)})
    cfg = PolicyConfig(obs_keys=task.obs_keys, obs_dim=o[0].shape[1], action_dim=task.action_dim, denoiser=args.denoiser,
                       down_dims=tuple(args.down_dims), mlp_hidden=args.mlp_hidden, mlp_layers=args.mlp_layers,
                       sampler=args.sampler, num_inference_steps=args.inference_steps,
                       horizon=task.prediction_horizon)
    report = train_policy(o, a, ov, av, args.out, cfg, tc, resume=args.resume, train_clean=clean, valid_clean=clean_v,
                          task=task.name)
    print(json.dumps(report, indent=2))
    return 0



def joined_arrays(paths, task, split):
    """(executed actions, states) per episode, the episodes of every path in turn, each checked
    against the task's widths."""
    a, s = _joined(paths, lambda path: _training_arrays(path, task, split)[1:])
    fits_task(paths, task, {"actions": (a, task.action_dim), "states": (s, task.state_dim)})
    return a, s


def fits_task(paths, task, arrays: dict) -> None:
    """Refuse data of another task (or another layout) before any training: every episode's
    ``arrays[name] = (episodes, width)`` rows must be that wide."""
    for name, (episodes, width) in arrays.items():
        wrong = sorted({int(e.shape[1]) for e in episodes if e.ndim != 2 or e.shape[1] != width})
        if wrong:
            raise ValueError(f"{', '.join(map(str, paths))}: {name} {wrong[0]} wide, the {task.name} task's are {width}: "
                             f"data of another task? Give {task.name} data (--data) or that task (--task)")



def cmd_train_wm(args) -> int:
    from diffsim_guide.checkpoint import save_trained
    from diffsim_guide.device import pick_device
    from learned_wm import WMTrainConfig, WorldModelConfig, train_world_model

    task = task_of(args)
    _training_options(args, {"--hidden": args.hidden, "--layers": args.layers})
    tc = WMTrainConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr, loss=args.loss, seed=args.seed,
                       device=str(pick_device(args.device)), time_limit_s=args.time_limit,
                       contact_weight=args.contact_weight)
    args.horizon = task.prediction_horizon if args.horizon is None else args.horizon
    at_least("--horizon", args.horizon)
    data = args.data or [task.default_data]
    a, s = joined_arrays(data, task, "train")
    if not a:
        raise ValueError(f"{', '.join(map(str, data))}: no training episodes (its train split is empty)")
    av, sv = joined_arrays(data, task, "valid")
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

    task = task_of(args)
    for option, where in (("--json", args.json), ("--plot", args.plot)):
        output_file(option, where)
    a, s = joined_arrays(args.data or [task.default_data], task, args.split)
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



def cmd_convert_checkpoint(args) -> int:
    from diffsim_guide.checkpoint import convert

    if not args.trust:
        raise ValueError("converting unpickles the whole file, which can run code it holds: "
                         "pass --trust if you know where it comes from")
    info = convert(args.checkpoint, args.out)
    print(f"wrote {args.out}: a {info['kind']} checkpoint of plain data ({', '.join(info['keys'])})")
    return 0
