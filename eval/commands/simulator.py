"""The simulator's commands: check-sim (fidelity against robosuite) and compare-gradients."""

from __future__ import annotations

import json
from pathlib import Path

from diffsim_guide import jsonio
from eval import store
from eval.commands.common import at_least, output_file, task_of, valid_demos


def cmd_check_sim(args) -> int:
    from diffsim_guide.dynamics import check_engine
    from eval.fidelity import compare_cases, demo_starts, load_cases, record_cases, save_cases

    task = task_of(args)
    at_least("--states", args.states)
    at_least("--threads", args.threads)
    output_file("--json", args.json)
    output_file("--save-cases", args.save_cases)
    if not args.no_engine:
        check_engine(args.engine)  # before minutes of recording
    if args.cases:  # recorded elsewhere: no robosuite needed here
        cases = load_cases(args.cases)
    else:
        h = task.prediction_horizon
        cases = record_cases(task, demo_starts(valid_demos(args, task), args.states, h, args.seed), h, seed=args.seed)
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

    task = task_of(args)
    at_least("--states", args.states)
    at_least("--full", args.full, 0)
    at_least("--first-state", args.first_state, 0)
    at_least("--threads", args.threads)
    if not all(math.isfinite(h) and h > 0 for h in args.steps):
        raise ValueError(f"--steps must be finite numbers > 0 (finite-difference steps), got {args.steps}")
    if args.full > args.states or args.first_state >= args.states:
        raise ValueError(f"--full ({args.full}) and --first-state ({args.first_state}) must be below --states ({args.states})")
    if args.report_only:  # the rows there (of one run, or of processes' ranges concatenated), as they are
        return _gradient_report(Path(args.out))
    eps = valid_demos(args, task)
    config = EvalConfig(task=task.name, policy=args.policy or task.default_policy, wm=args.wm or task.default_wm,
                        spec=args.spec or task.default_spec, sim=SimConfig(threads=args.threads))
    policy = load_policy(config.policy, expect={"action_dim": task.action_dim})
    if args.autodiff:
        from diffsim_guide.dynamics import check_available

        check_available(args.autodiff)  # before minutes of work
    out = Path(args.out)
    rows = out / "rows.jsonl"
    if store.exists(rows) and not args.resume:
        raise FileExistsError(f"{rows} (or its packed .gz) exists: pass --resume to continue it, or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    if args.per_phase is not None:
        at_least("--per-phase", args.per_phase)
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
    if not store.exists(rows_file) or not request.exists():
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
