"""``vpa export lerobot DATASET --out DIR``: write a dataset in the LeRobot v3 layout (from its
index, which must be up to date)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "export"
HELP = "Export a dataset to other ecosystems (lerobot: the LeRobot v3 dataset layout)."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="format", metavar="FORMAT", required=True)
    lr = sub.add_parser("lerobot", help="LeRobot v3: meta/info.json, meta/episodes, "
                        "meta/stats.json, meta/tasks.parquet, data/chunk-000/file-000.parquet",
                        description="Export to the LeRobot v3 layout (images as PNG bytes).")
    lr.add_argument("dataset", help="dataset folder or URI (run `vpa build` first)")
    lr.add_argument("--out", type=Path, required=True, help="new folder to write")
    lr.add_argument("--fps", type=float, default=10.0, help="frames per second (default 10)")
    lr.add_argument("--task", default="", help="task text of every episode "
                    "(default: 'manipulate the <domain>')")
    lr.add_argument("--streams", nargs="+", help="streams to export (default: all)")
    lr.add_argument("--with-observations", action="store_true",
                    help="also export frames without an action (observation episodes, each "
                         "episode's last frame): action zeros, flagged vpa.has_action=false; "
                         "by default only frames a policy can learn from")
    lr.add_argument("--json", action="store_true", help="print the report as JSON")


def run(args: argparse.Namespace) -> int:
    """Exit 0 when the export was written."""
    from vpa.export.lerobot import export_lerobot
    from vpa.log.remote import dataset_folder

    report = export_lerobot(dataset_folder(args.dataset), args.out, fps=args.fps,
                            task=args.task or None, streams=args.streams,
                            observations=args.with_observations)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"{args.out}: LeRobot v3, {report['total_episodes']} episodes, "
              f"{report['total_frames']} frames")
    return 0
