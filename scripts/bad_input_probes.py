"""The reliability issue's bad-input probes, rerun: one line per probe with the command, its exit
code, its first line on stderr, the number of stderr lines and the peak resident memory (MB), and
whether the crafted files' marker was created. Run from the checkout's root with the venv active:

    python scripts/bad_input_probes.py
"""
import lzma
import os
import pickle
import shutil
import subprocess
import tempfile

import torch

W = tempfile.mkdtemp(prefix="probes-")
MARK = f"{W}/MARKER"


class P:
    def __reduce__(self):
        return os.system, (f"touch {MARK}",)


ck = torch.load("checkpoints/policy.pt", weights_only=True)
ck["x"] = P()
torch.save(ck, f"{W}/evil.pt")
with lzma.open(f"{W}/evil.pkl.xz", "wb") as f:
    pickle.dump([P()], f)
open(f"{W}/notlzma.npz", "wb").write(b"junk")
os.makedirs(f"{W}/dir", exist_ok=True)
open(f"{W}/c.last.pt", "wb").write(b"corrupt")
rows = []
def run(name, argv):
    t = subprocess.run(["/usr/bin/time", "-f", "%M", "diffsim-guide", *argv], capture_output=True, text=True, timeout=600)
    lines = [l for l in t.stderr.splitlines() if l.strip() and "robosuite" not in l and "WARNING" not in l and "warn(" not in l]
    mem = lines[-1] if lines and lines[-1].isdigit() else "?"
    msg = [l for l in lines[:-1] if l.strip()]
    first = msg[0] if msg else (t.stdout.strip().splitlines() or [""])[-1]
    rows.append((name, " ".join(argv)[:90], t.returncode, first[:150], len(msg), int(mem) // 1024 if mem != "?" else mem))
run("crafted --policy", ["eval", "--policy", f"{W}/evil.pt", "--episodes", "1", "--out", f"{W}/o1"])
run("crafted --wm", ["eval", "--wm", f"{W}/evil.pt", "--episodes", "1", "--out", f"{W}/o2"])
run("crafted --cases", ["check-sim", "--cases", f"{W}/evil.pkl.xz"])
run("non-lzma --cases", ["check-sim", "--cases", f"{W}/notlzma.npz"])
run("check-sim --states 1e9", ["check-sim", "--states", "1000000000"])
run("compare-gradients --states 1e9", ["compare-gradients", "--states", "1000000000", "--out", f"{W}/g"])
run("eval --episodes 1e12", ["eval", "--episodes", "1000000000000", "--out", f"{W}/o3"])
run("anchor episode, F[0,1e12]", ["eval", "--anchor", "episode", "--spec", "F[0,1000000000000](can_bin_dist < 0)", "--episodes", "1", "--out", f"{W}/o4"])
run("rollouts --first-seed -1e10", ["rollouts", "--first-seed", "-10000000000", "--episodes", "1", "--out", f"{W}/o5"])
run("eval --first-seed -1", ["eval", "--first-seed", "-1", "--episodes", "1", "--out", f"{W}/o6"])
run("eval --first-seed 2**70", ["eval", "--first-seed", str(2**70), "--episodes", "1", "--out", f"{W}/o7"])
run("train-policy --lr inf", ["train-policy", "--data", "data/can_arrays.npz", "--lr", "inf", "--out", f"{W}/p.pt"])
run("train-wm --hidden 0", ["train-wm", "--data", "data/can_arrays.npz", "--hidden", "0", "--out", f"{W}/w.pt"])
run("train-wm --layers 0", ["train-wm", "--data", "data/can_arrays.npz", "--layers", "0", "--out", f"{W}/w.pt"])
run("train-policy --down-dims 0", ["train-policy", "--data", "data/can_arrays.npz", "--down-dims", "0", "--out", f"{W}/p.pt"])
for extra in (["--steps", "0"], ["--steps", "nan"], ["--full", "5", "--states", "2"], ["--full", "-1"], ["--first-state", "-1"]):
    run("compare-gradients " + " ".join(extra), ["compare-gradients", *extra, "--out", f"{W}/g2"])
run("eval --out ''", ["eval", "--episodes", "1", "--out", ""])
run("eval --spec ''", ["eval", "--episodes", "1", "--spec", "", "--out", f"{W}/o8"])
run("demos --workers 0", ["demos", "--workers", "0", "--num", "1", "--out", f"{W}/d.hdf5"])
run("--spec-file DIR", ["eval", "--spec-file", f"{W}/dir", "--episodes", "1", "--out", f"{W}/o9"])
run("eval-wm --json DIR", ["eval-wm", "--json", f"{W}/dir"])
shutil.copy(f"{W}/c.last.pt", f"{W}/q.last.pt")
run("train-policy --resume, corrupt .last.pt", ["train-policy", "--data", "data/can_arrays.npz", "--out", f"{W}/q.pt", "--resume", "--steps", "2"])
run("arrays --out x", ["arrays", "--data", "data/can_valid.hdf5", "--out", f"{W}/x"])
for r in rows:
    print(" | ".join(str(x) for x in r))
print("marker created:", os.path.exists(MARK))
shutil.rmtree(W, ignore_errors=True)
