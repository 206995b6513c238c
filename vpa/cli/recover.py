"""``vpa recover FILE.partial... | DIR``: turn crashed recordings into valid episodes marked
``recovered``, keeping every complete message; never overwrites anything."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from vpa.constants import PARTIAL_SUFFIX
from vpa.errors import VpaError
from vpa.log.dataset import list_partials
from vpa.log.recover import ACTION_REMOVED_LEFTOVER, recover_partial

NAME = "recover"
HELP = ("Turn unfinished recordings (.mcap.partial) into valid episodes marked 'recovered', "
        "keeping every complete message.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("paths", type=Path, nargs="+", metavar="PATH",
                        help=f"{PARTIAL_SUFFIX} files, or a dataset folder (all its partials)")
    parser.add_argument("--force-remove-leftover", action="store_true",
                        help="delete a partial whose complete episode already exists and holds "
                             "the same recording (a crash between publishing and cleaning up)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    """Exit 0 when every partial was handled, 2 when any failed (each failure one line)."""
    partials: list[Path] = []
    for path in args.paths:
        if path.is_dir():
            found = list_partials(path)
            if not found and not args.json:
                print(f"{path}: no {PARTIAL_SUFFIX} files; nothing to recover")
            partials.extend(found)
        else:
            partials.append(path)
    done: list[dict[str, Any]] = []
    failed: list[dict[str, str]] = []
    for p in partials:
        try:
            r = recover_partial(p, force_remove_leftover=args.force_remove_leftover)
        except VpaError as exc:
            failed.append({"partial": str(p), "error": str(exc)})
            print(f"vpa recover: error: {exc}", file=sys.stderr)
            continue
        done.append({"partial": str(r.partial), "episode": str(r.episode), "action": r.action,
                     "messages": r.messages, "steps": r.steps, "dropped": r.dropped,
                     "stop_reason": r.stop_reason})
        if args.json:
            continue
        if r.action == ACTION_REMOVED_LEFTOVER:
            print(f"{r.partial}: removed leftover; {r.episode} is complete "
                  f"({r.messages} messages)")
        else:
            # a partial normally just ends (EndOfFile); anything else is worth a word
            why = (f"; its tail was unreadable ({r.stop_reason})"
                   if r.stop_reason not in ("", "EndOfFile") else "")
            lost = f", {r.dropped} dropped (channel lost)" if r.dropped else ""
            print(f"{r.partial} -> {r.episode}: recovered, {r.messages} messages, "
                  f"{r.steps} steps{lost}{why}")
    if args.json:
        print(json.dumps({"recovered": done, "failed": failed}, indent=2))
    return 2 if failed else 0
