"""``vpa record SPEC``: record the episodes a recorder spec describes into a dataset folder."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vpa.parallel import add_ray_argument

NAME = "record"
HELP = "record episodes from a recorder spec (recorders/*.toml) into a dataset folder"

DEFAULT_ROOT = Path("datasets")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``vpa record``."""
    parser.add_argument("spec", type=Path,
                        help="recorder spec, e.g. recorders/two-block-human.toml")
    parser.add_argument("--episodes", type=int, default=None,
                        help="episodes the folder holds for this spec and seed when done "
                             "(default: the spec's [record] episodes); the missing ones are "
                             "recorded, so a rerun of a killed recording finishes it")
    parser.add_argument("--add", action="store_true",
                        help="record --episodes new episodes after the highest index present")
    parser.add_argument("--out", default=None,
                        help="dataset folder or URI, e.g. s3://bucket/prefix (default: "
                             "datasets/<domain>)")
    parser.add_argument("--workers", type=int, default=1,
                        help="worker processes, one pybullet client each (default: 1)")
    parser.add_argument("--seed", type=int, default=None,
                        help="spec seed (default: the spec's [record] seed)")
    add_ray_argument(parser)
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Record; print the summary. Exit 130 when interrupted (finished episodes stay)."""
    # Heavy imports here, not at module level: every `vpa` command imports this module.
    from vpa.record.recorder import record
    from vpa.record.spec import load_spec

    spec = load_spec(args.spec).with_overrides(episodes=args.episodes, seed=args.seed)
    out = args.out if args.out is not None else DEFAULT_ROOT / spec.domain
    progress = False if args.no_progress else None
    if args.ray is not None:
        from vpa.parallel import make_backend

        with make_backend(ray=args.ray) as backend:
            summary = record(spec, out, progress=progress, backend=backend, add=args.add)
    else:
        summary = record(spec, out, workers=args.workers, progress=progress, add=args.add)
    if args.json:
        print(json.dumps(summary.to_dict(), sort_keys=True))
    else:
        print("\n".join(summary.lines()))
        from vpa.log.remote import is_uri

        look = "vpa replay {} --spawn" if is_uri(summary.folder) else "vpa info {}"
        print(f"look at it: {look.format(summary.folder)}")
    return 130 if summary.interrupted else 0
