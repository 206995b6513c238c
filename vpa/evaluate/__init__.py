"""Evaluation: task suites, the paper's metrics, tables computed from execution episodes.

    from vpa.evaluate import EvalConfig, evaluate, build_report
    result = evaluate(EvalConfig(suite="block-wall", methods=("vpa", "inverse-only"),
                                 cigan="runs/c", inverse="runs/i", out="runs/eval"))
    print(result.report.markdown())
    build_report("runs/eval").to_json()     # the same tables, from the episodes alone

Modules: :mod:`~vpa.evaluate.suites` (seeded task files), :mod:`~vpa.evaluate.methods`
(method names, table rows), :mod:`~vpa.evaluate.run` (running a suite, resumable),
:mod:`~vpa.evaluate.executions` (episodes → outcomes), :mod:`~vpa.evaluate.metrics`,
:mod:`~vpa.plan.checks` (rope plan checks), :mod:`~vpa.evaluate.report` (tables,
Markdown, JSON), :mod:`~vpa.evaluate.figure` (PNG), :mod:`~vpa.evaluate.paper` (the paper's
numbers).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vpa.evaluate.report import Report, build_report
    from vpa.evaluate.report_files import write_report
    from vpa.evaluate.run import EvalConfig, EvalResult, evaluate
    from vpa.evaluate.suites import Suite, load_suite, make_suite

__all__ = ["EvalConfig", "EvalResult", "Report", "Suite", "build_report", "evaluate",
           "load_suite", "make_suite", "write_report"]

_LAZY = {"Report": "report", "build_report": "report", "write_report": "report_files",
         "EvalConfig": "run", "EvalResult": "run", "evaluate": "run", "Suite": "suites",
         "load_suite": "suites", "make_suite": "suites"}


def __getattr__(name: str) -> Any:
    # Lazy (PEP 562): the `vpa` command imports every subcommand module at start; importing
    # vpa.evaluate must not pull in torch and pybullet until they are used.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"vpa.evaluate.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
