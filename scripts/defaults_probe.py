"""Every command run once with its defaults in a fresh clone, and the clone's ``git status`` after
each: a command that writes, by default, anywhere but the ignored ``runs/`` (or deletes a tracked
file) shows up as a line of ``git status --porcelain``. Long commands (training, an evaluation of
50 episodes) are interrupted after ``--seconds`` with SIGINT, as a user's Ctrl-C would: where they
write is chosen before their work starts, and an interrupted run keeps what it wrote.

One row a command (both robosuite tasks): the command, its exit code (130: interrupted), seconds,
the folders it made under ``runs/``, and ``git status``'s lines (none: clean).

    python scripts/defaults_probe.py [--seconds 40] [--markdown]

Run from the checkout's root with the venv active; it clones HEAD into a temporary folder (the
ignored data a clean clone lacks stays absent: a command that needs it says what to run first).
Exits 1 when a command left the clone's tree changed."""

from __future__ import annotations

import argparse
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COMMANDS = ("demos", "arrays", "train-policy", "train-wm", "eval-wm", "check-sim", "compare-gradients", "eval",
            "rollouts", "signals", "report")
# convert-checkpoint has no default input (it rewrites the checkpoint it is given, to --out)


def _run(clone: Path, argv: list[str], seconds: float) -> tuple[int, float, str]:
    t0 = time.time()
    p = subprocess.Popen([sys.executable, "-m", "eval.cli", *argv], cwd=clone, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = p.communicate(timeout=seconds)
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGINT)
        try:
            out, _ = p.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            p.kill()
            out, _ = p.communicate()
    lines = [ln for ln in (out or "").replace("\r", "\n").splitlines() if ln.strip()]
    return p.returncode, time.time() - t0, lines[-1][:100] if lines else ""


def _status(clone: Path) -> list[str]:
    r = subprocess.run(["git", "status", "--porcelain"], cwd=clone, capture_output=True, text=True, check=True)
    return r.stdout.splitlines()


def _runs(clone: Path) -> set[str]:
    root = clone / "runs"
    return {str(p.relative_to(root)) for p in (*root.glob("*"), *root.glob("*/*"))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=40.0, help="interrupt a command after this long (default 40)")
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="defaults-"))
    clone = work / "clone"
    subprocess.run(["git", "clone", "-q", str(Path.cwd()), str(clone)], check=True)
    rows, dirty = [], False
    try:
        for task in ("can", "lift"):
            for cmd in COMMANDS:
                if task != "can" and cmd == "report":
                    continue  # report reads the task from the run it is given
                argv = [cmd] if task == "can" else [cmd, "--task", task]
                before = _runs(clone)
                rc, s, last = _run(clone, argv, args.seconds)
                status = _status(clone)
                dirty |= bool(status)
                new = _runs(clone) - before
                made = sorted(p for p in new if not any(p.startswith(q + "/") for q in new))  # a new folder, not its files
                rows.append((" ".join(argv), rc, s, ", ".join(made) or "-", "; ".join(status) or "clean", last))
                print(f"{rows[-1][0]:<32} rc={rc:<4} {s:6.1f} s  runs/: {rows[-1][3]:<40} git: {rows[-1][4]}",
                      flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if args.markdown:
        print("\n| command | exit | s | made under runs/ | git status | last line |\n|---|---|---|---|---|---|")
        for r in rows:
            print(f"| `{r[0]}` | {r[1]} | {r[2]:.0f} | {r[3]} | {r[4]} | {r[5].replace('|', '/')} |")
    print(f"{sum(r[4] == 'clean' for r in rows)} of {len(rows)} commands left the clone's tree clean")
    return 1 if dirty else 0


if __name__ == "__main__":
    sys.exit(main())
