"""One suite run against another, formula by formula, on the seeds both ran: base's
satisfaction, then each run's guided satisfaction, vacuity, success, the task's first
violation rate (Can: the tilt's) and declined chunks (for progress among them), and its flags.

    python scripts/suite_before_after.py eval/tasks/can/specs.toml runs/suite_no_rule runs/suite_rule \
        --labels "no progress" "progress 0.02"

Each run folder is a ``diffsim-guide eval --spec-file`` OUT (``base/`` and one folder per formula);
base is read from the first run that has it. Prints a markdown table; exits 1 when the two runs
share no seed."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from eval.report import declined_text  # noqa: E402
from eval.store import exists, read_episodes  # noqa: E402
from eval.suite import _pct, load_suite, summarize_suite  # noqa: E402
from eval.tasks import get_task  # noqa: E402


def _episodes(run: Path, suite) -> dict:
    out = {}
    for name in ["base", *(s.name for s in suite)]:
        path = run / name / "episodes.jsonl"
        if exists(path):
            out[name] = read_episodes(path)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("spec_file")
    p.add_argument("runs", nargs=2, metavar="RUN")
    p.add_argument("--labels", nargs=2, default=None, help="the two runs' names in the table (default: their folders)")
    p.add_argument("--task", default="can")
    args = p.parse_args(argv)
    task = get_task(args.task)
    suite = load_suite(args.spec_file, {s.name for s in task.signal_table}, task.phases)
    runs = [_episodes(Path(r), suite) for r in args.runs]
    labels = args.labels or args.runs
    base = next((r["base"] for r in runs if "base" in r), [])
    seeds = None
    for r in runs:
        for s in suite:
            if r.get(s.name):  # a formula one run lacks is a row of dashes, not a reason to share no seed
                have = {e["seed"] for e in r[s.name] if e["method"] != "base"}
                seeds = have if seeds is None else seeds & have
    seeds = (seeds or set()) & {e["seed"] for e in base}
    if not seeds:
        print("the two runs (and base) share no seed", file=sys.stderr)
        return 1
    summaries = [summarize_suite(suite, {"base": base, **{k: v for k, v in r.items() if k != "base"}}, task, seeds, 16)
                 for r in runs]
    rates = summaries[0]["task_rates"]
    head = "| Formula | Satisfied, base (%) |"
    for lab in labels:
        head += f" Satisfied, {lab} (%) | Vacuous, {lab} (%) | Success, {lab} (%) |" + "".join(f" {h}, {lab} |" for h, _ in rates[:1]) \
            + f" Declined, {lab} | Flags, {lab} |"
    lines = [head, "|---|---|" + "---|---|---|---|---|---|" * len(labels)]
    for rows in zip(*(s["rows"] for s in summaries)):
        cells = [rows[0]["methods"].get("base", {})]
        line = f"| `{rows[0]['formula']}` | {_pct(cells[0].get('reading'))} |"
        for r in rows:
            guided = [m for m in r["methods"] if m != "base"]
            c = r["methods"][guided[0]] if guided else None
            if c is None:
                line += " - | - | - |" + " - |" * len(rates[:1]) + " - | - |"
                continue
            line += (f" {_pct(c['reading'])} | {_pct(c.get('vacuous'))} | {_pct(c['success'])} |" + "".join(f" {_pct(c.get(k))} |" for _, k in rates[:1])
                     + f" {declined_text(c)} | {', '.join(r['flags'].get(guided[0], [])) or '-'} |")
        lines.append(line)
    lo, hi = min(seeds), max(seeds)
    print("\n".join(lines) + f"\n\n{len(seeds)} seeds, {lo} to {hi}; rates in percent of episodes [Wilson 95%].")
    return 0


if __name__ == "__main__":
    sys.exit(main())
