"""Whether two runs recorded the same episodes: every (method, seed) of the first run compared
field by field with the second's, timings (``*_ms``, ``*_s``) and the commit aside, numbers at
the precision the log keeps (``eval.store.compact``: float32).

    python scripts/same_episodes.py RUN_A/episodes.jsonl RUN_B/episodes.jsonl.gz [--trajectory]

``--trajectory`` compares only what the episode did (the tilt at every step, the steps, the first
success, the first chunk's actions, success): runs recorded by code whose metrics or records have
gained fields since. Exits 1 when an episode of the first run differs from, or is missing in, the
second."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from eval.store import compact, read_episodes  # noqa: E402


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items() if not (k.endswith(("_ms", "_s")) or k == "commit")}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    return x


TRAJECTORY = ("tilt_deg", "steps", "success", "success_step", "first_actions")


def main(a: str, b: str, trajectory: bool = False) -> int:
    keep = (lambda e: {k: compact(e.get(k), k) for k in TRAJECTORY}) if trajectory else (lambda e: _clean(compact(e)))
    first = {(e["method"], e["seed"]): keep(e) for e in read_episodes(Path(a))}
    second = {(e["method"], e["seed"]): keep(e) for e in read_episodes(Path(b))}
    differ = [k for k in first if first[k] != second.get(k)]
    what = "trajectories" if trajectory else "timings and commit aside"
    print(f"{len(first) - len(differ)} of {len(first)} episodes of {a} identical in {b} ({what})")
    for k in differ[:10]:
        fields = sorted(f for f in first[k] if first[k][f] != (second.get(k) or {}).get(f)) if k in second else ["missing"]
        print(f"  {k[0]} seed {k[1]}: {', '.join(fields[:6])}")
    return 1 if differ else 0


if __name__ == "__main__":
    args = [x for x in sys.argv[1:] if x != "--trajectory"]
    if len(args) != 2:
        sys.exit(__doc__)
    sys.exit(main(args[0], args[1], trajectory="--trajectory" in sys.argv[1:]))
