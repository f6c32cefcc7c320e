"""A dataset's validation demonstrations without their simulator states: the small file a task
ships so that check-sim and compare-gradients start from the same states on a clean clone.

    python scripts/valid_subset.py --task lift data/lift/demos.hdf5 data/lift/valid.hdf5

The seeds, actions, observations and attributes are kept (the starts replay the actions from
the seed); ``states`` become empty [T, 0] arrays and ``model_file`` is dropped."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from eval.tasks import get_task, names  # noqa: E402
from eval.tasks.robomimic import read_dataset, write_dataset  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="can", choices=names())
    p.add_argument("data", help="the full robomimic HDF5")
    p.add_argument("out", help="the validation subset to write")
    args = p.parse_args()
    task = get_task(args.task)
    eps, env_args = read_dataset(args.data, task.state_layout, split="valid")
    if not eps:
        sys.exit(f"{args.data} has no validation demonstrations")
    eps = [replace(e, states=np.zeros((e.num_samples, 0)), model_file="") for e in eps]
    write_dataset(args.out, eps, env_args, valid_fraction=1.0)
    print(f"wrote {args.out}: {len(eps)} validation demonstrations, {Path(args.out).stat().st_size / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
