"""Acting: the VPA loop (plan, track with the inverse model, advance or replan), the
inverse-only baseline, tasks, models, and the execution log every run writes.

    from vpa.act import ActConfig, Models, Task, run_task
    models = Models.load("runs/cigan", "runs/inverse", "runs/classifier")
    result = run_task(task, models, ActConfig(method="vpa"), "runs/exec")
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from vpa.act.config import ActConfig

if TYPE_CHECKING:
    from vpa.act.execution_log import ExecutionLog
    from vpa.act.loop import ExecutionResult, run_task
    from vpa.act.runs import Models
    from vpa.act.task import Task, make_task_env, sample_task

__all__ = ["ActConfig", "ExecutionLog", "ExecutionResult", "Models", "Task", "make_task_env",
           "run_task", "sample_task"]

_LAZY = {"ExecutionLog": "execution_log", "ExecutionResult": "loop", "run_task": "loop",
         "Models": "runs", "Task": "task", "make_task_env": "task", "sample_task": "task"}


def __getattr__(name: str) -> Any:
    # Lazy (PEP 562): the command line reads ActConfig for its flags; torch and the
    # simulator load when a task runs.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"vpa.act.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
