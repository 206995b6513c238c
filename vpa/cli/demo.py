"""``vpa demo``: the experiment ``experiments/demo.toml`` (``vpa run demo``) — block-wall
recorded, small models trained, VPA evaluated against the inverse-only baseline; prints the
best configuration's result and the table, saves the report and a replay of a few executions.

The work lives in :mod:`vpa.experiments.demo`; a second run reuses every stage that is done.
"""

from __future__ import annotations

import argparse
import json

NAME = "demo"
HELP = ("the main job (experiments/demo.toml): block-wall recorded, small models trained, VPA "
        "vs inverse-only evaluated and reported, executions saved for Rerun (a rerun reuses "
        "what exists)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``vpa demo``."""
    from vpa.cli.run import add_experiment_arguments

    add_experiment_arguments(parser)
    parser.add_argument("--tasks", type=int, default=None,
                        help="block-wall suite tasks to evaluate (default: the file's 20; "
                             "the same as --set eval.tasks=N)")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch CPU threads (--set threads=N)")
    parser.add_argument("--record-only", action="store_true",
                        help="only record and index the demo dataset (seconds)")


def run(args: argparse.Namespace) -> int:
    """Run the demo; print the headline, the table and where everything is."""
    from vpa.cli.run import print_result, summary
    from vpa.errors import SpecError
    from vpa.experiments.demo import headline, run_demo

    sets = list(args.set)
    if args.tasks is not None:
        if args.tasks < 1:
            raise SpecError(f"--tasks {args.tasks}: must be >= 1")
        sets.append(f"eval.tasks={args.tasks}")
    if args.threads is not None:
        sets.append(f"threads={args.threads}")
    result = run_demo(args.out, preset=args.preset, sets=sets, record_only=args.record_only)
    if args.record_only:
        out = {name: d for name, d in result.datasets.items()}
        if args.json:
            print(json.dumps({"datasets": out, "stages": [s.to_dict() for s in result.stages]},
                             sort_keys=True))
        else:
            for s in result.stages:
                print(f"{s.name}: {s.detail} ({s.seconds:.1f} s)")
            for name, d in out.items():
                print(f"  data {name}: {d['folder']}   (vpa info {d['folder']})")
        return 0
    if args.json:
        print(json.dumps({**summary(result), "headline": headline(result)}, indent=2,
                         sort_keys=True))
        return 0
    for line in headline(result):
        print(line)
    print()
    print_result(result, "vpa demo")
    return 0
