"""``vpa demo``: block-wall end to end — record, train small models, evaluate VPA against the
inverse-only baseline, print the table, save the report and a replay of a few executions.

The work lives in :mod:`vpa.experiments.demo`; a second run reuses every stage that is already done.
"""

from __future__ import annotations

import argparse
import json

NAME = "demo"
HELP = ("the main job: block-wall recorded, small models trained, VPA vs inverse-only "
        "evaluated and reported, executions saved for Rerun (a rerun reuses what exists)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``vpa demo``."""
    from vpa.experiments.demo import DemoConfig

    d = DemoConfig()
    parser.add_argument("--dataset", default=d.dataset, help=f"dataset folder ({d.dataset})")
    parser.add_argument("--runs", default=d.runs, help=f"models, evaluation, replay ({d.runs})")
    parser.add_argument("--tasks", type=int, default=d.tasks,
                        help=f"block-wall suite tasks to evaluate (default {d.tasks})")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads")
    parser.add_argument("--record-only", action="store_true",
                        help="only record the demo dataset (seconds) and summarise it")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    """Run the demo; print its table and where everything is."""
    from vpa.errors import SpecError
    from vpa.experiments.demo import DemoConfig, run_demo

    if args.tasks < 1:
        raise SpecError(f"--tasks {args.tasks}: must be >= 1")
    cfg = DemoConfig(dataset=args.dataset, runs=args.runs, tasks=args.tasks,
                     threads=args.threads)
    if args.record_only:
        from vpa.record.demo_dataset import demo_dataset

        summary = demo_dataset(cfg.dataset, labelled=cfg.labelled,
                               observation=cfg.observation, steps=20, workers=2)
        print(json.dumps(summary.to_dict(), sort_keys=True) if args.json
              else "\n".join(summary.lines()))
        return 0
    out = run_demo(cfg)
    if args.json:
        print(json.dumps(out, indent=2, sort_keys=True))
        return 0
    print(out["markdown"])
    print(f"\nvpa demo finished in {out['seconds']:.0f} s")
    print(f"  dataset   {out['dataset']['folder']}   (vpa info {out['dataset']['folder']})")
    for name, path in out["models"].items():
        print(f"  {name:<11}{path}   (losses.png, samples/)")
    for path in out["report"].values():
        print(f"  report    {path}")
    if out["rrd"]:
        print(f"  replay    {out['rrd']}   (rerun {out['rrd']})")
    return 0
