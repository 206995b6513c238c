"""``vpa info PATH``: describe an MCAP file (any MCAP; episode facts when it is one) or a
dataset folder (episodes, totals by stream and domain, partials and bad files apart)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vpa.log.inspect import format_file, format_folder, inspect_file, inspect_folder

NAME = "info"
HELP = ("Describe an MCAP file or a dataset folder: topics, types, counts, time span, "
        "attachments, metadata, and the episode facts of vpa episodes.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", type=Path, help="an .mcap / .mcap.partial file or a dataset folder")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    """Exit 0; 1 when a folder holds bad files (listed, the rest still summarised)."""
    path: Path = args.path
    if path.is_dir():
        folder = inspect_folder(path)
        print(json.dumps(folder.to_json(), indent=2) if args.json else format_folder(folder))
        if folder.bad:
            print(f"vpa info: {len(folder.bad)} bad file(s) in {path}", file=sys.stderr)
            return 1
        return 0
    info = inspect_file(path)
    print(json.dumps(info.to_json(), indent=2) if args.json else format_file(info))
    if info.episode_error:
        return 1
    return 0
