"""The ``diffsim-guide`` command line: a thin layer over library functions.

    diffsim-guide demos --num 200 --out data/can_multimodal.hdf5 --seed 0
    diffsim-guide train-policy --data data/can_multimodal.hdf5 --out checkpoints/policy.pt
    diffsim-guide train-wm --data data/can_multimodal.hdf5 --out checkpoints/wm.pt
    diffsim-guide eval --episodes 50 --workers 2 --out runs/eval

Run ``diffsim-guide COMMAND --help`` for each command's options.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

DEFAULT_DATA = "data/can_multimodal.hdf5"


def _parse_mixture(text: str) -> dict:
    out = {}
    for part in text.split(","):
        try:
            k, v = part.split("=")
            out[k.strip()] = float(v)
        except ValueError:
            raise argparse.ArgumentTypeError(f"mixture must look like 'upright=0.25,tilt=0.75', got {text!r}")
    return out


def cmd_demos(args) -> int:
    from eval.demos import generate

    summary = generate(args.num, args.out, seed=args.seed, mixture=args.mixture, workers=args.workers)
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.out}, its .summary.json and .tilt_hist.png")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="diffsim-guide", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demos", help="generate scripted multimodal Can demonstrations (robomimic HDF5)",
                       description="Record scripted pick-and-place demonstrations with behaviour modes "
                       "(upright carry, tilted carry); failed attempts are discarded and counted.")
    d.add_argument("--num", type=int, default=200, help="successful demonstrations to keep (default 200)")
    d.add_argument("--out", default=DEFAULT_DATA, help=f"output HDF5 (default {DEFAULT_DATA})")
    d.add_argument("--seed", type=int, default=0, help="seed of the attempt sequence (default 0)")
    d.add_argument("--mixture", type=_parse_mixture, default=None, help="mode weights, e.g. 'upright=0.25,tilt=0.75' (the default)")
    d.add_argument("--workers", type=int, default=1, help="parallel processes (the result does not depend on it)")
    d.set_defaults(func=cmd_demos)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, RuntimeError) as e:
        print(f"diffsim-guide {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
