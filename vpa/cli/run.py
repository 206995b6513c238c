"""``vpa run EXPERIMENT``: every stage of an experiment file (record → build → train each
model → eval → report), reusing what is finished and resuming what is not."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

NAME = "run"
HELP = ("run an experiment file (experiments/*.toml: data, models, evaluation) end to end; "
        "a rerun reuses what is finished and resumes what is not")


def add_experiment_arguments(parser: argparse.ArgumentParser) -> None:
    """``--preset``, ``--out``, ``--set``, ``--json``: shared with ``vpa demo``."""
    parser.add_argument("--preset", default="",
                        help="train every model on this preset's schedule (debug: the whole "
                             "experiment in seconds, with the file's [debug] sizes)")
    parser.add_argument("--out", type=Path, default=None,
                        help="run folder (default runs/NAME, runs/NAME-PRESET with --preset)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a setting of the experiment (dotted key, TOML value), "
                             "e.g. --set eval.tasks=5 --set models.cigan.epochs=2")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``vpa run``."""
    parser.add_argument("experiment",
                        help="an experiment file, or a name in experiments/ (e.g. demo)")
    add_experiment_arguments(parser)


def default_out(name: str, preset: str) -> Path:
    """``runs/NAME`` (``runs/NAME-PRESET`` with a preset)."""
    return Path("runs") / (f"{name}-{preset}" if preset else name)


def summary(result: Any) -> dict[str, Any]:
    """The JSON summary of a run."""
    return {"out": str(result.out), "seconds": round(result.seconds, 1),
            "stages": [s.to_dict() for s in result.stages], "models": result.models,
            "datasets": result.datasets, "report": result.report, "rrd": result.rrd,
            "markdown": result.markdown}


def print_result(result: Any, what: str) -> None:
    """The table and where everything is."""
    print(result.markdown)
    print(f"\n{what} finished in {result.seconds:.0f} s → {result.out}")
    for name, d in result.datasets.items():
        print(f"  data {name:<9}{d['folder']}   (vpa info {d['folder']})")
    for name, path in result.models.items():
        print(f"  {name:<14}{path}   (losses.png, samples/)")
    for path in result.report.values():
        print(f"  report        {path}")
    if result.rrd:
        print(f"  replay        {result.rrd}   (rerun {result.rrd})")


def run(args: argparse.Namespace) -> int:
    """Run ``vpa run``."""
    from vpa.experiments.runner import run_experiment
    from vpa.experiments.spec import load_experiment

    exp = load_experiment(args.experiment, preset=args.preset, sets=args.set)
    out = args.out if args.out is not None else default_out(exp.name, exp.preset)
    result = run_experiment(exp, out)
    if args.json:
        print(json.dumps(summary(result), indent=2, sort_keys=True))
    else:
        print_result(result, f"vpa run {exp.name}")
    return 0
