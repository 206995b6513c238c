"""Evaluation as one task per suite task (every method's executions of it), on a backend.

    with make_backend(ray="local") as backend:
        evaluate(cfg, backend=backend)

Each worker loads the models once (per evaluation) and runs the executions of the task it is
handed into the run folder, exactly as :func:`vpa.evaluate.run.evaluate` does in-process;
every execution is seeded by the config alone, so the episodes and ``report.json`` are the
same. A task whose worker died runs again: its executions' ``.partial`` files are moved into
``aborted/`` first, as a resumed evaluation does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vpa.constants import PARTIAL_SUFFIX
from vpa.evaluate.jobs import JobRunner, check_logged
from vpa.log.dataset import move_aside
from vpa.parallel import Backend

_RUNNERS: dict[str, Any] = {}  # per worker process: the loaded models of one evaluation


@dataclass(frozen=True)
class TaskJobs:
    """The executions of one suite task: the config, the run folder's parts, the jobs."""

    cfg: Any  # EvalConfig
    executions: str
    aborted: str
    domain: str
    jobs: tuple[Any, ...]  # Job


def eval_task(item: TaskJobs, attempt: int) -> list[Any]:
    """Run the executions of one task (on a worker); their ExecutionResults, in job order."""
    if attempt > 0:
        for job in item.jobs:
            partial = Path(item.executions) / f"{job.episode_id}{PARTIAL_SUFFIX}"
            if partial.exists():
                move_aside(partial, Path(item.aborted))
    key = repr((item.cfg, item.executions))
    runner = _RUNNERS.get(key)
    if runner is None:
        threads = getattr(item.cfg, "threads", 0)
        if threads:
            import torch

            torch.set_num_threads(threads)
        runner = _RUNNERS[key] = JobRunner(item.cfg, Path(item.executions), item.domain)
    return [runner.run(job) for job in item.jobs]


def run_jobs(backend: Backend, cfg: Any, executions: Path, aborted: Path, domain: str,
             todo: Sequence[Any], bar: Any) -> int:
    """Run ``todo`` (Jobs) on ``backend``, one task per suite task; the successes.

    Every result is checked against its episode as the in-process loop does.
    """
    groups: dict[str, list[Any]] = {}
    for job in todo:
        groups.setdefault(job.task.task_id, []).append(job)
    items = [TaskJobs(cfg, str(executions), str(aborted), domain, tuple(jobs))
             for jobs in groups.values()]
    wins = runs = 0
    for i, results in backend.map(eval_task, items):
        for job, result in zip(items[i].jobs, results, strict=True):
            check_logged(result, job)
            wins += bool(result.success)
            runs += 1
        bar.set_postfix_str(f"success {wins}/{runs}")
        bar.update(len(results))
    return wins
