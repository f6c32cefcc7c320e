"""Two methods (or one method in two runs) compared seed by seed, on the seeds both ran: the
episode rates as exact McNemar tests (seeds fixed and broken by B against A) and the average
maximum tilt as a mean difference with Wilcoxon's signed-rank test.

    python scripts/paired.py RUN_A[:METHOD] RUN_B[:METHOD]

METHOD defaults to the run's only guided method (its last method when there are several)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from eval.scoring import mcnemar  # noqa: E402
from eval.store import read_episodes  # noqa: E402

RATES = (("success", "success", True), ("transport violations", "violation", False),
         ("whole-episode violations", "violation_episode", False))


def _episodes(arg: str) -> tuple[str, dict[int, dict]]:
    run, _, method = arg.partition(":")
    eps = read_episodes(Path(run) / "episodes.jsonl")
    methods = list(dict.fromkeys(e["method"] for e in eps))
    if not methods:
        raise SystemExit(f"{run}: no finished episodes")
    method = method or methods[-1]
    if method not in methods:
        raise SystemExit(f"{run}: no method {method!r} (it has {', '.join(methods)})")
    return f"{run}:{method}", {e["seed"]: e for e in eps if e["method"] == method}


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    (name_a, a), (name_b, b) = _episodes(argv[0]), _episodes(argv[1])
    seeds = sorted(set(a) & set(b))
    print(f"A = {name_a}, B = {name_b}: {len(seeds)} seeds in both")
    for label, key, good in RATES:
        outcome = lambda e: bool(e[key]) == good  # noqa: E731
        m = mcnemar({s: outcome(a[s]) for s in seeds}, {s: outcome(b[s]) for s in seeds})
        print(f"{label:26s} A {sum(bool(a[s][key]) for s in seeds):3d}, B {sum(bool(b[s][key]) for s in seeds):3d} "
              f"of {len(seeds)}; B fixed {m['fixed']}, broke {m['broke']}, p = {m['p']:.2g}")
    ta = np.array([a[s]["max_tilt_deg"] for s in seeds if a[s]["max_tilt_deg"] is not None and b[s]["max_tilt_deg"] is not None])
    tb = np.array([b[s]["max_tilt_deg"] for s in seeds if a[s]["max_tilt_deg"] is not None and b[s]["max_tilt_deg"] is not None])
    from scipy.stats import wilcoxon

    p = float(wilcoxon(ta, tb).pvalue) if np.any(ta != tb) else 1.0
    print(f"{'avg. max tilt (deg)':26s} A {ta.mean():.2f}, B {tb.mean():.2f} over {len(ta)} seeds; B - A "
          f"{(tb - ta).mean():+.2f}, lower in {int((tb < ta).sum())}, Wilcoxon p = {p:.2g}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
