"""``evaluate``: run every task of a suite with every method, log each run, report.

    report = evaluate(EvalConfig(suite="block-wall", methods=("vpa", "vpa:hand",
                                 "inverse-only"), cigan="runs/bw-cigan",
                                 inverse="runs/bw-inverse", classifier="runs/bw-clf",
                                 out="runs/eval-bw"))
    print(report.markdown())

Layout of a run folder::

    runs/NAME/eval.json          the resolved config (a rerun must match it)
    runs/NAME/executions/*.mcap  one execution episode per (task, method[, candidate])
    runs/NAME/aborted/           .partial files of killed runs, moved aside on resume
    runs/NAME/report.{json,md,png}  the tables (rebuilt by `vpa report runs/NAME`)

Resumable: an execution whose episode exists is not run again, so a killed evaluation picks
up where it stopped and adding a method to a finished run only runs that method. Episode ids
are ``<task_id>-<method slug>`` (``-k<K>`` for hand-selection candidates).

The settings of every execution are ``EvalConfig.act`` (:class:`vpa.act.ActConfig`), the
method's own (planner, selection, final approach), and for what is left unset the domain's
profile (:mod:`vpa.domains`: a step budget sized to the domain's step length, the rope's
redraw check). Inverse-only and batch RL run under the same ``max_steps``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vpa.config import describe_difference
from vpa.errors import SpecError, VpaError
from vpa.evaluate import report as report_mod
from vpa.evaluate.config import DEFAULT_METHODS as DEFAULT_METHODS  # re-exported
from vpa.evaluate.config import EvalConfig as EvalConfig  # re-exported
from vpa.evaluate.jobs import Job as Job  # re-exported
from vpa.evaluate.jobs import JobRunner, act_config_for, check_logged, jobs_of
from vpa.evaluate.report import EXECUTIONS_DIR, Report, build_report
from vpa.evaluate.report_files import write_report
from vpa.evaluate.suites import Suite, load_suite
from vpa.log.dataset import list_episodes, list_partials

if TYPE_CHECKING:
    from vpa.parallel import Backend

EVAL_JSON = "eval.json"
ABORTED_DIR = "aborted"

# Fields a rerun may change: they decide which executions exist, not how one runs.
_RESUMABLE = ("methods", "tasks", "report", "figure", "device", "threads")
# Runs a rerun may name when the first run did not (a method added later may need them).
_ADDABLE = ("cigan", "inverse", "classifier", "vae", "dataset")


@dataclass
class EvalResult:
    """What :func:`evaluate` did.

    Attributes:
        report: the tables, computed from the run folder's episodes.
        ran: executions run this time; skipped: already in the folder.
        seconds: wall time.
        paths: the report files written.
        configurations: per method (not batch RL), the settings it ran with, in one line.
    """

    report: Report
    ran: int
    skipped: int
    seconds: float
    paths: dict[str, Path] = field(default_factory=dict)
    configurations: dict[str, str] = field(default_factory=dict)


def _saved_config(out: Path) -> EvalConfig | None:
    """The config an earlier run of the folder saved (None: a new folder).

    Raises:
        SpecError: ``eval.json`` is unreadable or not an evaluation's config.
    """
    path = out / EVAL_JSON
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
        if not isinstance(data, dict):
            raise ValueError("not a table")
        data.pop("suite_name", None)
        return EvalConfig.from_dict(_upgrade(data))
    except (OSError, ValueError, VpaError) as exc:
        raise SpecError(f"{path} is not an evaluation's config ({exc}); choose another "
                        "--out") from None


def _upgrade(data: dict[str, Any]) -> dict[str, Any]:
    """An ``eval.json`` of the flat layout (``act``, ``rl`` as free tables) in today's."""
    act = data.get("act")
    if isinstance(act, dict) and not isinstance(act.get("plan"), dict):
        act = dict(act)
        plan = dict(act.pop("plan_options", {}) or {})
        for old, new in (("planner", "planner"), ("waypoints", "waypoints"),
                         ("n_plan_samples", "samples"), ("select", "select"), ("seed", "seed")):
            if old in act:
                plan[new] = act.pop(old)
        data = {**data, "act": {**act, "plan": plan} if plan else act}
    if data.get("rl") == {}:
        data = {**data, "rl": None}
    return data


def _check_resume(out: Path, cfg: EvalConfig) -> None:
    saved = _saved_config(out)
    if saved is None:
        return
    old, mine = saved.to_dict(), cfg.to_dict()
    skip = {k for k in mine if k in _RESUMABLE or (k in _ADDABLE and not old.get(k))}
    differ = describe_difference(old, mine, skip)
    if differ is not None:
        raise SpecError(f"{out} holds an evaluation with another config ({differ}); resume "
                        "with the same settings (methods and --tasks may change) or choose "
                        "another --out")


def _write_config(out: Path, cfg: EvalConfig, suite: Suite) -> None:
    """Save the config; ``methods`` accumulates over reruns (the folder holds them all)."""
    merged = cfg.to_dict()
    saved = _saved_config(out)
    if saved is not None:
        merged["methods"] = list(dict.fromkeys([*saved.methods, *cfg.methods]))
    merged["suite_name"] = suite.name
    saved_path = out / EVAL_JSON
    tmp = saved_path.with_name(f".{EVAL_JSON}.tmp")
    tmp.write_text(json.dumps(merged, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, saved_path)


def _move_partials(executions: Path, out: Path) -> list[str]:
    """Move ``.partial`` files of killed runs aside (they would block the rerun's ids)."""
    moved = []
    partials = list_partials(executions)
    if partials:
        aside = out / ABORTED_DIR
        aside.mkdir(exist_ok=True)
        for p in partials:
            target = aside / p.name
            n = 1
            while target.exists():
                target = aside / f"{p.name}.{n}"
                n += 1
            os.replace(p, target)
            moved.append(p.name)
    return moved


def evaluate(cfg: EvalConfig, *, progress: bool | None = None,
             backend: Backend | None = None) -> EvalResult:
    """Run a suite with every method (skipping executions already logged), then report.

    Args:
        cfg: the evaluation.
        progress: show a progress bar on stderr (None: only on a terminal).
        backend: run one task per suite task there (e.g. Ray; see
            :mod:`vpa.evaluate.distributed`) instead of in this process.

    Returns:
        The report (computed from the episodes of the run folder) and what was run.

    Raises:
        SpecError: a bad suite, method or config, or a run folder of another evaluation.
        ModelError: a model run is missing or does not fit the suite's domain.
        LogWriteError: an execution episode could not be written.
    """
    import torch
    from tqdm import tqdm

    t0 = time.perf_counter()
    out = Path(cfg.out)
    suite = load_suite(cfg.suite).head(cfg.tasks)
    methods = cfg.parsed_methods
    report_mod.check_out_folder(out, (EVAL_JSON, ABORTED_DIR))  # a file, or foreign files
    _check_resume(out, cfg)
    for m in methods:  # a bad act setting is an error before anything is written
        if not m.is_batch_rl:
            act_config_for(suite.domain, cfg, m, 0 if m.select == "hand" else -1)
    executions = out / EXECUTIONS_DIR
    executions.mkdir(parents=True, exist_ok=True)
    _write_config(out, cfg, suite)
    _move_partials(executions, out)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    runner = JobRunner(cfg, executions, suite.domain)
    hand = runner.hand_candidates() if any(m.select == "hand" for m in methods) else 0
    jobs = jobs_of(suite, methods, hand)
    present = {p.name[:-len(".mcap")] for p in list_episodes(executions)}
    todo = [j for j in jobs if j.episode_id not in present]
    configurations = {m.name: runner.act_config(suite.domain, m, 0 if m.select == "hand" else -1)
                      .describe() for m in methods if not m.is_batch_rl}
    wins = 0
    with tqdm(total=len(jobs), initial=len(jobs) - len(todo), unit="run",
              desc=f"eval {suite.name}", file=sys.stderr, disable=None if progress is None
              else not progress, dynamic_ncols=True) as bar:
        if backend is not None:
            from vpa.evaluate.distributed import run_jobs

            run_jobs(backend, cfg, executions, out / ABORTED_DIR, suite.domain, todo, bar)
        for i, job in enumerate(todo if backend is None else ()):
            bar.set_postfix_str(f"{job.task.task_id} {job.method.name}", refresh=True)
            result = runner.run(job)
            check_logged(result, job)
            wins += bool(result.success)
            bar.set_postfix_str(f"{job.task.task_id} {job.method.name} "
                                f"success {wins}/{i + 1}")
            bar.update(1)
    report = build_report(out)
    paths = write_report(report, out, figure=cfg.figure) if cfg.report else {}
    return EvalResult(report, len(todo), len(jobs) - len(todo), time.perf_counter() - t0, paths,
                      configurations)
