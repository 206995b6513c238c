"""``vpa build DATASET``: build or update the dataset index (``DATASET/index/``): episode and
transition tables, the decoded frame cache, stats, splits and provenance. Incremental; delete
``index/`` (or pass ``--full``) to rebuild from scratch — the result is the same."""

from __future__ import annotations

import argparse
import json
import sys

from tqdm import tqdm

from vpa.cli._options import add_flags, add_set, flag_values
from vpa.data.config import BuildConfig
from vpa.log.dataset import list_episodes

NAME = "build"
HELP = ("Build the dataset index (episodes + transitions tables, frame cache, stats, splits, "
        "provenance) under DATASET/index/; only new or changed episodes are read.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", help="dataset folder of episode files, or a URI "
                                        "(s3://bucket/prefix: indexed in a local cache)")
    add_flags(parser, BuildConfig, ("seed", "val_fraction"))
    add_set(parser, "val_fraction=0.2")
    parser.add_argument("--full", action="store_true", help="ignore the previous index")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def run(args: argparse.Namespace) -> int:
    """Exit 0 when every episode was indexed, 1 when some were refused (named, one line
    each; the others are indexed), 2 when nothing was indexed."""
    from vpa.data.build import build_index  # pyarrow: only when building
    from vpa.log.remote import dataset_folder

    cfg = BuildConfig().replace(**flag_values(args, BuildConfig)).override(args.set)
    folder = dataset_folder(args.dataset)
    total = len(list_episodes(folder))
    with tqdm(total=total, unit="episode", disable=None, file=sys.stderr, leave=False) as bar:
        report = build_index(folder, config=cfg, full=args.full, progress=bar.update)
    for name, why in report.refused:
        print(f"vpa build: refused {report.folder.rstrip('/')}/{name}: {why}", file=sys.stderr)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        streams = ", ".join(f"{k} {v}" for k, v in report.streams.items())
        print(f"{report.folder}/index: {report.episodes} episodes ({streams}), "
              f"{report.frames} frames; read {report.read}, reused {report.reused}, "
              f"removed {report.removed}; {report.seconds:.1f} s\n"
              f"index_sha256 {report.index_sha256}")
    if report.refused:  # the index holds the good episodes; the refused ones are named above
        print(f"vpa build: {len(report.refused)} episode file(s) refused, not indexed",
              file=sys.stderr)
        return 1
    return 0
