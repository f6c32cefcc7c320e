"""The commands that read: report (a run's table again) and signals (a task's signal table)."""

from __future__ import annotations

from pathlib import Path

from eval.commands.common import task_of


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
    task = task_of(args)
    print("| signal | unit | typical scale | definition |\n|---|---|---|---|")
    for s in task.signal_table:
        print(f"| {s.name} | {s.unit} | {s.scale:.4g} | {s.definition} |")
    print(f"\ndefault formula of the {task.name} task: {task.default_spec}")
    print(f"the task's progress (do-no-harm's --progress-tol compares it, in m): {task.progress_definition}")
    return 0
