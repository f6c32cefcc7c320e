"""Where an evaluation's violations and failures happen, per method, from its episodes.jsonl.

    python scripts/violation_phases.py results/eval/episodes.jsonl [more.jsonl ...]

A violation is placed at the first step over 5 deg in the transport window: "at lift" (its
first 10 steps), "lowering/drop" (its last 15 steps) or "carry" (between). A failure is
"never lifted", "tipped over" (final tilt above 45 deg) or "not in bin, upright". For guided
methods it also counts the chunks that took gradients (predicted robustness below the default
margin, 1.0 in the signals' scales, at a guided step or at the end) and their time.

    python scripts/violation_phases.py runs/eval/episodes.jsonl --explain

``--explain`` adds, for every guided method, each seed on which it violates while the base
policy on the same seed succeeds without violating, or fails where base succeeds, with the chunk that executed the first step over 5 deg:
its predicted robustness (normalized: 0 is the 5-deg limit) for the policy's own chunk and for
the executed one, whether guidance was declined, and a cause:

- "predicted, not fixed": the dynamics predicted the executed chunk's violation (robustness
  below 0) and guidance did not lift it (a local gradient too weak, or pointing nowhere);
- "declined": guidance moved the chunk but predicted no better than the policy's own, which ran;
- "not predicted": the executed chunk was predicted to satisfy the formula and did not: the
  dynamics' prediction was wrong over those steps (the model's error, or contact the simulator
  resolved otherwise).
"""

import collections
import sys

import numpy as np


def _first_violation(r) -> int | None:
    """The first step over 5 deg in the transport window, or None."""
    t = np.array(r["tilt_deg"])
    w0, w1 = r["window"]
    over = np.nonzero(t[w0:w1] > 5)[0]
    return int(w0 + over[0]) if len(over) else None


def explain(rows):
    base = {r["seed"]: r for r in rows if r["method"] == "base" and "error" not in r}
    for m in sorted({r["method"] for r in rows if r["method"].startswith("guided")}):
        causes = collections.Counter()
        lines = []
        for r in sorted((r for r in rows if r["method"] == m and "error" not in r), key=lambda r: r["seed"]):
            b = base.get(r["seed"])
            if b is None:
                continue
            # base's violations are counted in its transport window: a base episode that never
            # lifts the can has none, so a guided violation is worse only against a base success
            worse = (r["violation"] and not b["violation"] and b["success"]) or (b["success"] and not r["success"])
            if not worse:
                if r["violation"] and not b["success"]:
                    lines.append(f"  seed {r['seed']}: violates where base failed (never scored): not counted")
                continue
            s = _first_violation(r)
            what = ("violates" if r["violation"] else "") + (" and fails" if not r["success"] else "")
            if s is None:
                lines.append(f"  seed {r['seed']}: fails without a violation ({r['steps']} steps)")
                causes["failure without violation"] += 1
                continue
            c = max((c for c in r["chunks"] if c["t"] <= s), key=lambda c: c["t"])
            if c["declined"]:
                cause = "declined"
            elif c["rho_final"] < 0:
                cause = "predicted, not fixed"
            else:
                cause = "not predicted"
            causes[cause] += 1
            lines.append(f"  seed {r['seed']}: {what.strip()}; first over 5 deg at step {s} ({r['tilt_deg'][s]:.1f} deg), "
                         f"chunk from step {c['t']}: predicted {c['rho_first']:+.3f} (own) -> {c['rho_final']:+.3f} "
                         f"(executed){', declined' if c['declined'] else ''}: {cause}")
        print(f"{m}: {sum(causes.values())} seeds worse than base: {dict(causes)}")
        print("\n".join(lines))


def main(rows):
    for m in sorted({r["method"] for r in rows}):
        R = [r for r in rows if r["method"] == m and "error" not in r]
        where, fails = collections.Counter(), collections.Counter()
        for r in R:
            t = np.array(r["tilt_deg"])
            w0, w1 = r["window"]
            if not r["success"]:
                fails["never lifted" if w1 == 0 else ("tipped over" if t[-1] > 45 else "not in bin, upright")] += 1
            if r["violation"]:
                s = _first_violation(r)
                i = 0 if s is None else s - w0
                where["at lift" if i < 10 else ("lowering/drop" if i >= w1 - w0 - 15 else "carry")] += 1
        print(f"{m}: {len(R)} episodes, {sum(r['success'] for r in R)} successes; "
              f"failures {dict(fails)}; violations {dict(where)}")
        # chunks that took gradients: below the guidance margin (1 deg) at a guided step or at the end
        chunks = [c for r in R for c in r.get("chunks", [])]
        needy = [c["chunk_ms"] for c in chunks if m.startswith("guided") and min(c["rho_first"], c["rho_denoised"]) < 1.0]
        if needy:
            print(f"  {len(needy)} of {len(chunks)} chunks below the margin: {np.mean(needy):.0f} ms each on average "
                  f"(median {np.median(needy):.0f})")


if __name__ == "__main__":
    from eval.store import read_episodes  # episodes.jsonl or its packed episodes.jsonl.gz

    rows = [r for p in sys.argv[1:] if p != "--explain" for r in read_episodes(p)]
    main(rows)
    if "--explain" in sys.argv[1:]:
        explain(rows)
