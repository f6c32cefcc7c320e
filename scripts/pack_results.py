"""Pack the finished runs under ``results/`` for committing: every ``episodes.jsonl`` (and a
gradient comparison's ``rows.jsonl``) becomes a ``.jsonl.gz`` (``eval.store.pack``:
byte-reproducible), which every reader of the project reads as it is and ``--resume`` unpacks. A folder whose run is in progress (its
``.lock`` held) is left alone.

    python scripts/pack_results.py [FOLDER ...]     (default: results)
"""

from __future__ import annotations

import fcntl
import sys
from pathlib import Path

from eval.store import pack


def in_progress(folder: Path) -> bool:
    lock = folder / ".lock"
    if not lock.exists():
        return False
    with open(lock) as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(f, fcntl.LOCK_UN)
    return False


def main(folders: list[str]) -> int:
    before = after = 0
    for path in sorted(p for f in folders for name in ("episodes.jsonl", "rows.jsonl") for p in Path(f).rglob(name)):
        if in_progress(path.parent):
            print(f"{path}: a run holds its folder; left as it is")
            continue
        size = path.stat().st_size
        packed = pack(path)
        before, after = before + size, after + packed.stat().st_size
        print(f"{packed}: {size / 1e6:.2f} MB -> {packed.stat().st_size / 1e6:.2f} MB")
    print(f"packed {before / 1e6:.1f} MB into {after / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ["results"]))
