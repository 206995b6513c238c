"""``vpa demo``: record a small block-wall dataset (both streams) and say how to look at it.

Until planning exists this is the whole demo; the work lives in :mod:`vpa.record.demo` so a
fuller demo (record → train → plan → act → replay) can extend it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "demo"
HELP = "record a small block-wall demo dataset (reused when it exists) and summarise it"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``vpa demo``."""
    parser.add_argument("--out", type=Path, default=None,
                        help="dataset folder (default: datasets/demo-block-wall)")
    parser.add_argument("--labelled", type=int, default=10,
                        help="labelled (random-poke) episodes (default: 10)")
    parser.add_argument("--observation", type=int, default=10,
                        help="observation (human) episodes (default: 10)")
    parser.add_argument("--steps", type=int, default=20, help="steps per episode (default: 20)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    """Make the demo dataset; print its summary."""
    from vpa.errors import SpecError
    from vpa.record.demo import DEMO_FOLDER, demo_dataset

    bad = [f"--{k} {v}: must be >= {lo}" for k, v, lo in
           (("labelled", args.labelled, 0), ("observation", args.observation, 0),
            ("steps", args.steps, 1)) if v < lo]
    if bad:
        raise SpecError("; ".join(bad))
    summary = demo_dataset(args.out if args.out is not None else DEMO_FOLDER,
                           labelled=args.labelled, observation=args.observation,
                           steps=args.steps)
    if args.json:
        print(json.dumps(summary.to_dict(), sort_keys=True))
    else:
        print("\n".join(summary.lines()))
    return 0
