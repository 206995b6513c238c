"""``vpa replay PATH... [--save out.rrd] [--spawn] [--episodes ID,...] [--json]``."""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vpa.replay.layout import DEFAULT_MAX_TABS

NAME = "replay"
HELP = ("Replay episodes, datasets and executions (beside their plans) in Rerun: "
        "write a .rrd and/or open the viewer.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``vpa replay``."""
    parser.add_argument("paths", nargs="+", metavar="PATH",
                        help="episode files (.mcap, also a .partial) and dataset folders "
                             "(also URIs: s3://bucket/prefix)")
    parser.add_argument("--save", type=Path, metavar="OUT.rrd",
                        help="write the recording to this file (replaced if it exists); "
                             "required unless --spawn")
    parser.add_argument("--spawn", action="store_true",
                        help="open the Rerun viewer (on the saved file when --save is given, "
                             "else streaming to it)")
    parser.add_argument("--episodes", metavar="ID,...", default="",
                        help="only these episode ids (file stems), in this order")
    parser.add_argument("--max-tabs", type=int, default=DEFAULT_MAX_TABS, metavar="N",
                        help=f"at most N top-level tabs (tasks, plans, dataset episodes) in "
                             f"the layout (default {DEFAULT_MAX_TABS}); all are recorded")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _warn(text: str) -> None:
    print(f"vpa replay: warning: {text}", file=sys.stderr)


def _progress(sources: Sequence[Any]) -> Any:
    if len(sources) < 2 or not sys.stderr.isatty():
        return sources
    from tqdm import tqdm

    return tqdm(sources, desc="replay", unit="episode", file=sys.stderr, leave=False)


def run(args: argparse.Namespace) -> int:
    """Run ``vpa replay``."""
    from vpa.replay import ReplayConfig, replay  # imports rerun: only when replaying
    from vpa.replay.sources import check_save_path

    check_save_path(args.save)
    ids = tuple(i.strip() for i in args.episodes.split(",") if i.strip())
    from vpa.log.remote import dataset_folder, is_uri

    paths = tuple(str(dataset_folder(p)) if is_uri(p) else p for p in args.paths)
    cfg = ReplayConfig(paths=paths, save=args.save, spawn=args.spawn,
                       episodes=ids, max_tabs=args.max_tabs)
    result = replay(cfg, on_warning=_warn, progress=None if args.json else _progress)
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
        return 0
    streams = Counter(ep.stream for ep in result.episodes)
    what = ", ".join(f"{n} {s}" for s, n in sorted(streams.items()))
    where = str(result.output) if result.output else "the Rerun viewer"
    print(f"{where}: {len(result.episodes)} episode(s) ({what}), {result.frames} frames, "
          f"{result.tabs} with a view of their own, {result.seconds:.2f} s")
    if result.output and result.spawned:
        print(f"opened in the Rerun viewer; reopen with `rerun {result.output}`")
    elif result.output:
        print(f"open with `rerun {result.output}`")
    return 0
