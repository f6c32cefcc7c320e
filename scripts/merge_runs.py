"""One table for several run folders of the same formula and seeds (for example a row added later
in a folder of its own), each method's rates with their intervals and McNemar against base on
the seeds both hold:

    python scripts/merge_runs.py OUT SPEC FIRST_SEED EPISODES RUN[:SUFFIX] [RUN[:SUFFIX] ...]
    python scripts/merge_runs.py OUT RUN[:SUFFIX] [RUN[:SUFFIX] ...]   # the first run's formula and seeds

Writes OUT/table.md and OUT/summary.json; a (method, seed) found in two folders counts once (the
first folder's). ``RUN:SUFFIX`` names that folder's methods apart (``guided-learned`` becomes
``guided-learned-SUFFIX``): a run of the same method at another setting."""

import json
import sys
from pathlib import Path

from diffsim_guide import jsonio
from eval.report import markdown_table, summarize
from eval.store import read_episodes
from eval.tasks import get_task


def main(argv: list[str]) -> int:
    if len(argv) >= 2 and (Path(argv[1].partition(":")[0]) / "setup.json").exists():
        out, *runs = argv  # the formula and the seeds of the first run
        setup = json.loads((Path(runs[0].partition(":")[0]) / "setup.json").read_text())
        spec, seeds = setup["config"]["spec"], set(setup["seeds"])
    elif len(argv) >= 5:
        out, spec, first, n, *runs = argv
        seeds = set(range(int(first), int(first) + int(n)))
    else:
        sys.exit(__doc__)
    seen, episodes = set(), []
    for spec_run in runs:
        run, _, suffix = spec_run.partition(":")
        for e in read_episodes(Path(run) / "episodes.jsonl"):
            if suffix and e["method"] != "base":
                e = {**e, "method": f"{e['method']}-{suffix}"}
            if e["seed"] in seeds and (e["method"], e["seed"]) not in seen:
                seen.add((e["method"], e["seed"]))
                episodes.append(e)
    # the task of the first folder's run (each folder's setup.json names its configuration's)
    task = get_task(json.loads((Path(runs[0].partition(":")[0]) / "setup.json").read_text())["config"]["task"])
    summary = summarize(episodes, task, spec)
    Path(out).mkdir(parents=True, exist_ok=True)
    table = markdown_table(summary, task)
    (Path(out) / "table.md").write_text(table + "\n")
    (Path(out) / "summary.json").write_text(jsonio.dumps(summary, indent=1))
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
