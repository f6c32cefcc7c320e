"""Where an evaluation's violations and failures happen, per method, from its episodes.jsonl.

    python scripts/violation_phases.py results/eval/episodes.jsonl [more.jsonl ...]

A violation is placed at the first step over 5 deg in the transport window: "at lift" (its
first 10 steps), "lowering/drop" (its last 15 steps) or "carry" (between). A failure is
"never lifted", "tipped over" (final tilt above 45 deg) or "not in bin, upright". For guided
methods it also counts the chunks that took gradients (predicted robustness below the 1-deg
margin at a guided step or at the end) and their time.
"""

import collections
import json
import sys

import numpy as np


def main(paths):
    rows = [json.loads(line) for p in paths for line in open(p) if line.strip()]
    for m in sorted({r["method"] for r in rows}):
        R = [r for r in rows if r["method"] == m and "error" not in r]
        where, fails = collections.Counter(), collections.Counter()
        for r in R:
            t = np.array(r["tilt_deg"])
            w0, w1 = r["window"]
            if not r["success"]:
                fails["never lifted" if w1 == 0 else ("tipped over" if t[-1] > 45 else "not in bin, upright")] += 1
            if r["violation"]:
                win = t[w0:w1]
                i = int(np.argmax(win > 5))
                where["at lift" if i < 10 else ("lowering/drop" if i >= len(win) - 15 else "carry")] += 1
        print(f"{m}: {len(R)} episodes, {sum(r['success'] for r in R)} successes; "
              f"failures {dict(fails)}; violations {dict(where)}")
        # chunks that took gradients: below the guidance margin (1 deg) at a guided step or at the end
        chunks = [c for r in R for c in r.get("chunks", [])]
        needy = [c["chunk_ms"] for c in chunks if m.startswith("guided") and min(c["rho_first"], c["rho_denoised"]) < 1.0]
        if needy:
            print(f"  {len(needy)} of {len(chunks)} chunks below the margin: {np.mean(needy):.0f} ms each on average "
                  f"(median {np.median(needy):.0f})")


if __name__ == "__main__":
    main(sys.argv[1:])
