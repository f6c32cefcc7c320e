"""A run folder's episode log: ``episodes.jsonl``, one JSON line a finished episode, appended
and fsynced; packed to ``episodes.jsonl.gz`` for the record (a resume writes a plain file beside
it, and readers take both); a torn last line dropped; one run a folder at a time (``OutLock``).
Every line is written ``compact``: numbers at the precision they were computed in."""

from __future__ import annotations

import gzip
import json
import math
import os
import sys
from pathlib import Path

import numpy as np


def packed(path: Path) -> Path:
    """Where ``episodes.jsonl`` (or a comparison's ``rows.jsonl``) is kept packed (``.jsonl.gz``,
    ``pack``): the form in which finished runs are committed. Every reader here reads either."""
    path = Path(path)
    return path.with_name(path.name + ".gz")



def exists(path: Path) -> bool:
    """Whether ``episodes.jsonl`` is there, plain or packed."""
    return Path(path).exists() or packed(path).exists()



def pack(path: Path) -> Path:
    """Replace a finished run's ``episodes.jsonl`` by its gzip (byte-reproducible: no time stamp);
    ``--resume`` unpacks it again. Returns the packed file."""
    path = Path(path)
    target, tmp = packed(path), packed(path).with_suffix(".gz.tmp")
    with open(path, "rb") as src, open(tmp, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", compresslevel=9, mtime=0,
                                                                           filename="") as z:
        z.write(src.read())
    tmp.replace(target)
    path.unlink()
    return target



def unpack(path: Path) -> None:
    """A packed run being resumed with episodes to run: its lines back in ``episodes.jsonl``, which
    then holds all of them (every reader prefers it); the packed file stays as it was, so that a
    resume never removes a log (``pack`` replaces it with the longer one)."""
    tmp = path.with_suffix(".jsonl.tmp")
    tmp.write_bytes(gzip.decompress(packed(path).read_bytes()))
    tmp.replace(path)



def _unpacked_text(gz: Path) -> str:
    """A packed log's text; a torn or corrupt one is refused in one line (nothing is changed)."""
    import zlib

    try:
        return gzip.decompress(gz.read_bytes()).decode()
    except (EOFError, OSError, zlib.error, UnicodeDecodeError) as e:
        raise ValueError(f"{gz} is not a whole gzip log ({type(e).__name__}: {e}); restore it (git checkout, "
                         "or its copy) before reading or resuming the run") from None



def pending(out_dir, methods: list[str], seeds: list[int]) -> int:
    """How many of the (method, seed) episodes are not yet finished in ``out_dir``."""
    done = done_jobs(Path(out_dir) / "episodes.jsonl")
    return sum((m, s) not in done for m in methods for s in seeds)



def _records(path: Path):
    """Every complete line of ``episodes.jsonl`` (or its packed form) as a dict, in order; a torn
    line is skipped."""
    path = Path(path)
    if path.suffix == ".gz" and path.exists():  # the packed file named itself
        text = _unpacked_text(path)
    elif not path.exists() and packed(path).exists():
        text = _unpacked_text(packed(path))
    elif path.exists():
        text = path.read_text()
    else:
        return
    for line in text.splitlines():
        try:
            yield json.loads(line)
        except json.JSONDecodeError:
            continue



def done_jobs(path: Path) -> set:
    """(method, seed) of every finished episode in ``episodes.jsonl``."""
    return {(r["method"], r["seed"]) for r in _records(path) if "error" not in r}



def failed_jobs(path: Path) -> dict:
    """(method, seed) -> error of every episode in ``episodes.jsonl`` that failed and has not
    been run again since."""
    failed = {}
    for r in _records(path):
        if "error" in r:
            failed[(r["method"], r["seed"])] = r["error"]
        else:
            failed.pop((r["method"], r["seed"]), None)
    return failed



def drop_torn_line(path: Path) -> None:
    """A run killed mid-write leaves a last line without its newline: cut it off."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        path.write_bytes(data[: data.rfind(b"\n") + 1])



def read_episodes(path: Path) -> list[dict]:
    """The finished episodes of ``episodes.jsonl``, each (method, seed) once: a line repeated (a
    file joined by hand, a copy appended twice) is dropped with a warning, the first kept."""
    out, seen, repeated = [], set(), 0
    for r in _records(Path(path)):
        if "error" in r:
            continue
        key = (r["method"], r["seed"])
        if key in seen:
            repeated += 1
            continue
        seen.add(key)
        out.append(r)
    if repeated:
        print(f"warning: {path}: {repeated} repeated episode line(s) dropped (each method and seed counts once)",
              file=sys.stderr)
    return out


TIMING_DIGITS = {"_ms": 1, "_s": 3}  # a timing's decimals: 0.1 ms, 1 ms


def compact(record, key: str = ""):
    """``record`` as the log keeps it: a timing (a key ending ``_ms`` or ``_s``) to 0.1 ms, every
    other float to float32's shortest decimal (the precision the policy, the world model and the
    robustness are computed in: ``float32(compact(x)) == float32(x)``, and ``compact`` of a compact
    record is itself); a non-finite float is None, as ``jsonio`` writes it. A third of a log's packed size is the float64 digits of float32 values and
    the timings' noise. ``scripts/same_episodes.py`` compares episodes in this form."""
    if isinstance(record, dict):
        return {k: compact(v, k) for k, v in record.items()}
    if isinstance(record, (list, tuple)):
        return [compact(v, key) for v in record]
    if isinstance(record, float):
        if not math.isfinite(record):
            return None
        for suffix, digits in TIMING_DIGITS.items():
            if key.endswith(suffix):
                return round(record, digits)
        if abs(record) < 3e38:
            return float(str(np.float32(record)))
    return record



class OutLock:
    """An exclusive lock on a run folder (``.lock``, with the holder's pid) for as long as a run
    writes there: a second run on the same ``--out`` is refused, naming the first."""

    def __init__(self, out_dir: Path):
        self.path = Path(out_dir) / ".lock"
        self.f = None

    def __enter__(self):
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(self.path, "a+")
        try:
            fcntl.flock(self.f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.f.seek(0)
            holder = self.f.read().strip() or "unknown"
            self.f.close()
            raise ValueError(f"{self.path.parent} is in use by another run (pid {holder}): wait for it to end, "
                             "or choose another --out") from None
        self.f.seek(0)
        self.f.truncate()
        self.f.write(str(os.getpid()))
        self.f.flush()
        return self

    def __exit__(self, *exc):
        self.f.close()  # closing releases the lock
        return False
