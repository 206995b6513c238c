"""Acting: the VPA loop (plan, track with the inverse model, advance or replan), the
inverse-only baseline, tasks, models, and the execution log every run writes.

    from vpa.act import ActConfig, Models, Task, run_task
    models = Models.load("runs/cigan", "runs/inverse", "runs/classifier")
    result = run_task(task, models, ActConfig(method="vpa"), "runs/exec")
"""

from vpa.act.execution_log import ExecutionLog
from vpa.act.loop import ActConfig, ExecutionResult, run_task
from vpa.act.runs import Models
from vpa.act.task import Task, make_task_env, sample_task

__all__ = ["ActConfig", "ExecutionLog", "ExecutionResult", "Models", "Task", "make_task_env",
           "run_task", "sample_task"]
