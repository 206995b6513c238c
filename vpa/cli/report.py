"""``vpa report runs/NAME``: every table of an evaluation, from its execution episodes alone."""

from __future__ import annotations

import argparse
import json
import sys

NAME = "report"
HELP = ("compute the evaluation tables from the execution episodes of a run (Markdown, "
        "report.json, report.png); delete the report, rebuild it: same numbers")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``vpa report``."""
    p.add_argument("run", help="run folder of `vpa eval` (or a folder of execution episodes)")
    p.add_argument("--out", help="where to write report.{json,md,png} (default: the run folder)")
    p.add_argument("--no-figure", action="store_true", help="skip report.png")
    p.add_argument("--strip", type=int, default=3,
                   help="executions drawn as plan-vs-execution strips (default 3)")
    p.add_argument("--json", action="store_true", help="print report.json instead of Markdown")


def run(args: argparse.Namespace) -> int:
    """Run ``vpa report``."""
    from vpa.evaluate.report import build_report
    from vpa.evaluate.report_files import write_report

    report = build_report(args.run, progress=not args.json)
    paths = write_report(report, args.out, figure=not args.no_figure, strip=args.strip)
    if args.json:
        print(json.dumps(report.to_dict(), indent=1, sort_keys=True))
    else:
        print(report.markdown())
        for kind, path in paths.items():
            print(f"{kind}: {path}", file=sys.stderr)
    return 0
