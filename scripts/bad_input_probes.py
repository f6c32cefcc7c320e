"""The reliability issue's probes, rerun: every command given bad input (crafted pickles, counts out
of range, contradictory options, another task's files, torn or garbage data, resumes that would mix
configurations) and a few given good input that must leave the shipped files as they were. One row
a probe: its name, the command, the exit code, stderr's first message line, how many message lines,
and the verdict:

- a bad-input probe passes when it exits 2 with at most three message lines (a formula's parse error
  shows the formula and a caret) and wrote nothing where it was pointed;
- a good-input probe passes when it exits 0 and its check holds (the shipped files unchanged).

Run from the checkout's root with the venv active (about 5 minutes on 2 cores; nothing here trains
or runs an episode):

    python scripts/bad_input_probes.py [--markdown]

Exits 1 when any probe fails."""

from __future__ import annotations

import hashlib
import json
import lzma
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

W = Path(tempfile.mkdtemp(prefix="probes-"))
MARK = W / "MARKER"
NOISE = ("robosuite", "WARNING", "warn(", "UserWarning", "DeprecationWarning", "__logo__", '"""')


class _Evil:
    def __reduce__(self):
        return os.system, (f"touch {MARK}",)


def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _status(*paths) -> str:
    return subprocess.run(["git", "status", "--porcelain", "--", *paths], capture_output=True, text=True).stdout


def _untouched(*paths) -> bool:
    """``git status`` of ``paths`` as it was when the probes began (a checkout with work in progress
    keeps its own changes)."""
    return _status(*paths) == STATUS[paths]


def _files():
    """The crafted inputs, under W."""
    ck = torch.load("checkpoints/policy.pt", weights_only=True)
    torch.save({**ck, "x": _Evil()}, W / "evil.pt")
    with lzma.open(W / "evil.pkl.xz", "wb") as f:
        pickle.dump([_Evil()], f)
    (W / "notlzma.npz").write_bytes(b"junk")
    (W / "dir").mkdir()
    (W / "c.last.pt").write_bytes(b"corrupt")
    (W / "afile").write_text("x")
    # a checkpoint whose config says another size than its weights
    wrong = dict(ck, config=dict(ck["config"], mlp_hidden=ck["config"].get("mlp_hidden", 512) * 2))
    torch.save(wrong, W / "wrong_size.pt")
    # training arrays: the shipped validation demonstrations as a training set, then broken copies
    subprocess.run(["diffsim-guide", "arrays", "--data", "data/can_valid.hdf5", "--out", str(W / "v.npz")],
                   capture_output=True, check=True)
    z = dict(np.load(W / "v.npz"))
    good = {k.replace("valid_", "train_"): v for k, v in z.items() if k.startswith("valid_")}
    good.update({k: v for k, v in z.items() if k.startswith("valid_")})
    np.savez(W / "a.npz", **good)
    nan = dict(good, train_actions=np.where(np.arange(len(good["train_actions"]))[:, None] == 7, np.nan,
                                            good["train_actions"]).astype(np.float32))
    np.savez(W / "nan.npz", **nan)
    np.savez(W / "lengths.npz", **dict(good, train_lengths=good["train_lengths"] + 1))
    np.savez(W / "shapes.npz", **dict(good, train_obs=good["train_obs"][:, :5]))
    np.savez(W / "empty.npz")
    # a finished run to resume: the committed guided row, and broken copies of it
    for name in ("r", "r_noprog", "r_noconfig", "r_torn"):
        shutil.copytree("results/eval_progress", W / name, ignore=shutil.ignore_patterns("*.png", "*.csv"))
    s = json.loads((W / "r_noprog" / "setup.json").read_text())
    s.pop("progress")
    (W / "r_noprog" / "setup.json").write_text(json.dumps(s))
    s.pop("config")
    (W / "r_noconfig" / "setup.json").write_text(json.dumps(s))
    gz = (W / "r_torn" / "episodes.jsonl.gz").read_bytes()
    (W / "r_torn" / "episodes.jsonl.gz").write_bytes(gz[: len(gz) // 2])
    # suites: a UTF-8 BOM before an unknown signal (the BOM read, the signal refused), a TOML error,
    # two formulas of one name, a formula named like base's folder
    (W / "bom.toml").write_text('\ufeff[[spec]]\nname = "a"\nformula = "G(no_such < 1)"\n', encoding="utf-8")
    (W / "syntax.toml").write_text('[[spec]\nname = "a"\n')
    (W / "dup.toml").write_text('[[spec]]\nname = "a"\nformula = "G(can_tilt_deg < 5)"\n' * 2)
    (W / "base.toml").write_text('[[spec]]\nname = "base"\nformula = "G(can_tilt_deg < 5)"\n')


def _locked(path: Path):
    """A process holding the run folder's lock, as a second run would find it."""
    path.mkdir(parents=True, exist_ok=True)
    code = ("import fcntl, sys, time; f = open(sys.argv[1], 'a+'); fcntl.flock(f, fcntl.LOCK_EX); "
            "f.write('4242'); f.flush(); time.sleep(600)")
    return subprocess.Popen([sys.executable, "-c", code, str(path / ".lock")])


ROWS: list[tuple] = []
EVAL = ["eval", "--episodes", "1"]
_OUTS = iter(range(10_000))


def probe(name: str, argv: list[str], expect: str = "bad", out: str | None = None, check=None):
    """Run one probe; ``out``: the path it was pointed at (a bad input writes nothing there)."""
    existed = out is not None and Path(out).exists()
    t = subprocess.run(["diffsim-guide", *argv], capture_output=True, text=True, timeout=900)
    msg = [line for line in t.stderr.splitlines() if line.strip() and not any(n in line for n in NOISE)]
    first = msg[0] if msg else (t.stdout.strip().splitlines() or [""])[-1]
    if expect == "bad":
        wrote = out is not None and not existed and Path(out).exists()
        ok = t.returncode == 2 and 1 <= len(msg) <= 3 and not wrote
    else:
        ok = t.returncode == 0 and (check is None or bool(check()))
    ROWS.append((name, " ".join(argv).replace(str(W), "W")[:110], t.returncode, first.replace(str(W), "W")[:140],
                 len(msg), "pass" if ok else "FAIL"))


BAD_EVALS = [  # (name, options) of one-episode evals that must be refused before writing their --out
    ("crafted --policy", "--policy", str(W / "evil.pt")),
    ("crafted --wm", "--wm", str(W / "evil.pt")),
    ("checkpoint of another size", "--policy", str(W / "wrong_size.pt")),
    ("eval --workers 0", "--workers", "0"),
    ("eval --lockstep 0", "--lockstep", "0"),
    ("eval --first-seed -1", "--first-seed", "-1"),
    ("eval --first-seed 2**70", "--first-seed", str(2**70)),
    ("eval --first-seed abc", "--first-seed", "abc"),
    ("eval --final-steps 1e9", "--final-steps", "1000000000"),
    ("eval --sim-samples 1e9", "--sim-samples", "1000000000"),
    ("eval --sim-threads 0", "--sim-threads", "0"),
    ("eval --judge-samples 0", "--judge-samples", "0", "--methods", "guided-learned+mujoco"),
    ("eval --rank-samples 0", "--rank-samples", "0"),
    ("eval --conflict-after -1", "--conflict-after", "-1"),
    ("eval --time-limit -5", "--time-limit", "-5"),
    ("eval --video -1", "--video", "-1"),
    ("eval --scale nan", "--scale", "nan"),
    ("eval --last-k -1", "--last-k", "-1"),
    ("eval --progress-budget 2", "--progress-budget", "2"),
    ("--no-progress --progress-tol", "--no-progress", "--progress-tol", "0.05"),
    ("--progress-budget --no-progress", "--no-progress", "--progress-budget", "0.5"),
    ("--judge-samples without a judge", "--judge-samples", "4"),
    ("--rank-keeps-task without rank", "--methods", "guided-learned", "--rank-keeps-task"),
    ("--sim-estimator adjoint, MuJoCo C", "--methods", "guided-mujoco", "--sim-estimator", "adjoint"),
    ("--spec and --spec-file", "--spec", "G(can_tilt_deg < 5)", "--spec-file", "eval/tasks/can/specs.toml"),
    ("methods repeat", "--methods", "base", "base"),
    ("unknown method", "--methods", "guided-nothing"),
    ("guided-learned+learned", "--methods", "guided-learned+learned"),
    ("--guide-during bogus", "--guide-during", "bogus"),
    ("--judge-during bogus", "--judge-during", "bogus"),
    ("--anchor bogus", "--anchor", "bogus"),
    ("--task nope", "--task", "nope"),
    ("eval --spec ''", "--spec", ""),
    ("unknown signal", "--spec", "G(no_such < 1)"),
    ("parse error", "--spec", "G(can_tilt_deg < )"),
    ("unbounded F, chunk anchor", "--spec", "F(can_bin_dist < 0)"),
    ("F[0,100] past the prediction", "--spec", "F[0,100](can_bin_dist < 0)"),
    ("anchor episode, F[0,1e12]", "--anchor", "episode", "--spec", "F[0,1000000000000](can_bin_dist < 0)"),
    ("--spec-file DIR", "--spec-file", str(W / "dir")),
    ("--spec-file with a BOM, bad signal", "--spec-file", str(W / "bom.toml")),
    ("--spec-file TOML error", "--spec-file", str(W / "syntax.toml")),
    ("--spec-file two of one name", "--spec-file", str(W / "dup.toml")),
    ("--spec-file, a formula named base", "--spec-file", str(W / "base.toml")),
    ("eval --task lift, Can's policy", "--task", "lift", "--policy", "checkpoints/policy.pt"),
    ("eval, Lift's world model", "--wm", "checkpoints/lift/wm.pt", "--methods", "guided-learned"),
]


def bad_eval(name: str, *extra: str):
    """An eval of one episode with ``extra`` options, which must be refused before writing its --out."""
    out = str(W / f"e{next(_OUTS)}")
    probe(name, [*EVAL, *extra, "--out", out], out=out)


STATUS = {p: _status(*p) for p in (("results",), ("data",), ("results", "data", "checkpoints"))}


def main(markdown: bool) -> int:
    _files()
    o = lambda n: str(W / n)  # noqa: E731
    shipped = {p: _sha(p) for p in ("results/eval_progress/episodes.jsonl.gz", "checkpoints/policy.pt",
                                    "data/can_valid.hdf5")}

    # crafted files are refused, never executed
    for name, *extra in BAD_EVALS:
        bad_eval(name, *extra)
    probe("crafted --cases", ["check-sim", "--cases", o("evil.pkl.xz")])
    probe("non-lzma --cases", ["check-sim", "--cases", o("notlzma.npz")])
    probe("convert-checkpoint, no file", ["convert-checkpoint", o("none.pt"), "--out", o("c.pt")], out=o("c.pt"))

    # counts and sizes bounded before work
    probe("eval --episodes 1e12", ["eval", "--episodes", "1000000000000", "--out", o("o4")], out=o("o4"))
    probe("eval --episodes 0", ["eval", "--episodes", "0", "--out", o("o5")], out=o("o5"))
    probe("check-sim --states 1e9", ["check-sim", "--states", "1000000000"])
    probe("check-sim --states 0", ["check-sim", "--states", "0"])
    probe("check-sim --threads -1", ["check-sim", "--threads", "-1"])
    probe("compare-gradients --states 1e9", ["compare-gradients", "--states", "1000000000", "--out", o("g1")], out=o("g1"))
    for extra in (["--steps", "0"], ["--steps", "nan"], ["--full", "5", "--states", "2"], ["--full", "-1"],
                  ["--first-state", "-1"], ["--states", "0"]):
        probe("compare-gradients " + " ".join(extra), ["compare-gradients", *extra, "--out", o("g2")], out=o("g2"))
    probe("rollouts --first-seed -1e10", ["rollouts", "--first-seed", "-10000000000", "--episodes", "1",
                                          "--out", o("r1")], out=o("r1"))
    probe("rollouts --episodes 0", ["rollouts", "--episodes", "0", "--out", o("r2")], out=o("r2"))
    probe("demos --workers 0", ["demos", "--workers", "0", "--num", "1", "--out", o("d.hdf5")], out=o("d.hdf5"))
    probe("demos --num 0", ["demos", "--num", "0", "--out", o("d2.hdf5")], out=o("d2.hdf5"))
    probe("demos --noise-pos nan", ["demos", "--noise-pos", "nan", "--num", "1", "--out", o("d3.hdf5")], out=o("d3.hdf5"))
    probe("train-policy --lr inf", ["train-policy", "--data", o("a.npz"), "--lr", "inf", "--out", o("p1.pt")], out=o("p1.pt"))
    probe("train-policy --down-dims 0", ["train-policy", "--data", o("a.npz"), "--down-dims", "0", "--out", o("p2.pt")],
          out=o("p2.pt"))
    probe("train-policy --steps 0", ["train-policy", "--data", o("a.npz"), "--steps", "0", "--out", o("p3.pt")], out=o("p3.pt"))
    probe("train-wm --hidden 0", ["train-wm", "--data", o("a.npz"), "--hidden", "0", "--out", o("w1.pt")], out=o("w1.pt"))
    probe("train-wm --layers 0", ["train-wm", "--data", o("a.npz"), "--layers", "0", "--out", o("w2.pt")], out=o("w2.pt"))
    probe("train-wm --horizon 0", ["train-wm", "--data", o("a.npz"), "--horizon", "0", "--out", o("w3.pt")], out=o("w3.pt"))

    # contradictory options and options that would fail later
    probe("check-sim --engine learned", ["check-sim", "--engine", "learned"])

    # formulas and suites

    # another task's files
    probe("train-policy --task lift, Can's arrays", ["train-policy", "--task", "lift", "--data", o("a.npz"),
                                                    "--steps", "2", "--out", o("t3.pt")], out=o("t3.pt"))
    probe("train-wm --task lift, Can's arrays", ["train-wm", "--task", "lift", "--data", o("a.npz"), "--steps", "2",
                                                "--out", o("t4.pt")], out=o("t4.pt"))
    probe("check-sim --task lift, Can's demos", ["check-sim", "--task", "lift", "--data", "data/can_valid.hdf5"])
    probe("rollouts --task lift, Can's policy", ["rollouts", "--task", "lift", "--policy", "checkpoints/policy.pt",
                                                "--episodes", "1", "--out", o("t5")], out=o("t5"))
    probe("eval-wm --task lift, Can's demos", ["eval-wm", "--task", "lift", "--data", "data/can_valid.hdf5"])

    # data that would train garbage
    probe("train-policy, NaN in the arrays", ["train-policy", "--data", o("nan.npz"), "--steps", "2", "--out", o("n1.pt")],
          out=o("n1.pt"))
    probe("train-wm, NaN in the arrays", ["train-wm", "--data", o("nan.npz"), "--steps", "2", "--out", o("n2.pt")],
          out=o("n2.pt"))
    probe("train-policy, lengths off", ["train-policy", "--data", o("lengths.npz"), "--steps", "2", "--out", o("n3.pt")],
          out=o("n3.pt"))
    probe("train-policy, wrong shapes", ["train-policy", "--data", o("shapes.npz"), "--steps", "2", "--out", o("n4.pt")],
          out=o("n4.pt"))
    probe("train-policy, empty npz", ["train-policy", "--data", o("empty.npz"), "--steps", "2", "--out", o("n5.pt")],
          out=o("n5.pt"))
    probe("train-policy, a folder as --data", ["train-policy", "--data", o("dir"), "--steps", "2", "--out", o("n6.pt")],
          out=o("n6.pt"))
    probe("train-wm, no such data", ["train-wm", "--data", o("none.npz"), "--out", o("n7.pt")], out=o("n7.pt"))
    probe("arrays, a folder as --data", ["arrays", "--data", o("dir"), "--out", o("n8.npz")], out=o("n8.npz"))
    probe("eval-wm --wm missing", ["eval-wm", "--wm", o("none.pt")])
    probe("eval-wm --json DIR", ["eval-wm", "--json", o("dir")])
    shutil.copy(W / "c.last.pt", W / "q.last.pt")
    probe("train-policy --resume, corrupt state", ["train-policy", "--data", o("a.npz"), "--out", o("q.pt"), "--resume",
                                                   "--steps", "2"])

    # output folders and resumes
    probe("eval --out ''", [*EVAL, "--out", ""])
    probe("eval --out a file", [*EVAL, "--out", o("afile")])
    probe("eval over a finished run, no --resume", ["eval", "--episodes", "50", "--methods", "guided-learned",
                                                    "--out", o("r")])
    lock = _locked(W / "busy")
    try:
        probe("eval on a folder in use", [*EVAL, "--methods", "base", "--out", o("busy")])
    finally:
        lock.kill()
    probe("resume, another --scale", ["eval", "--episodes", "50", "--methods", "guided-learned", "--workers", "2",
                                      "--lockstep", "10", "--scale", "0.25", "--resume", "--out", o("r")])
    probe("resume, another --lockstep", ["eval", "--episodes", "50", "--methods", "guided-learned", "--workers", "2",
                                         "--lockstep", "5", "--resume", "--out", o("r")])
    probe("resume, setup.json without progress", ["eval", "--episodes", "50", "--methods", "guided-learned", "--workers", "2",
                                                  "--lockstep", "10", "--resume", "--out", o("r_noprog")])
    probe("resume, setup.json without config", ["eval", "--episodes", "50", "--methods", "guided-learned", "--workers", "2",
                                                "--lockstep", "10", "--resume", "--out", o("r_noconfig")])
    probe("resume, torn packed log", ["eval", "--episodes", "50", "--methods", "guided-learned", "--workers", "2",
                                      "--lockstep", "10", "--resume", "--out", o("r_torn")])
    probe("report, not a run folder", ["report", o("dir")])
    probe("report, torn packed log", ["report", o("r_torn")])

    # good input: results as asked, the shipped files as they were
    before = _sha(W / "r" / "episodes.jsonl.gz")
    probe("no-op resume keeps the packed log", ["eval", "--episodes", "50", "--methods", "guided-learned", "--workers", "2",
                                                "--lockstep", "10", "--resume", "--out", o("r")], expect="ok",
          check=lambda: (W / "r" / "episodes.jsonl.gz").exists() and _sha(W / "r" / "episodes.jsonl.gz") == before)
    probe("report of a committed run, elsewhere", ["report", "results/eval_progress", "--out", o("rep")], expect="ok",
          check=lambda: (W / "rep" / "table.md").exists() and _untouched("results"))
    probe("arrays to its own --out", ["arrays", "--data", "data/can_valid.hdf5", "--out", o("v2.npz")], expect="ok",
          check=lambda: (W / "v2.npz").exists() and _untouched("data"))
    probe("signals --task lift", ["signals", "--task", "lift"], expect="ok")

    unchanged = all(_sha(p) == h for p, h in shipped.items()) and _untouched("results", "data", "checkpoints")
    failed = [r for r in ROWS if r[-1] != "pass"]
    if markdown:
        print("| Probe | Command | Exit | First message line | Lines | Verdict |\n|---|---|---|---|---|---|")
        for r in ROWS:
            print("| " + " | ".join(str(x).replace("|", "\\|") for x in r) + " |")
    else:
        for r in ROWS:
            print(" | ".join(str(x) for x in r))
    print(f"\n{len(ROWS) - len(failed)} of {len(ROWS)} probes pass; crafted files' marker created: {MARK.exists()}; "
          f"the shipped files unchanged: {unchanged}")
    shutil.rmtree(W, ignore_errors=True)
    return 1 if failed or MARK.exists() or not unchanged else 0


if __name__ == "__main__":
    sys.exit(main("--markdown" in sys.argv[1:]))
