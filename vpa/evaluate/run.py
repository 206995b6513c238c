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
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vpa.act.config import ActConfig
from vpa.act.task import Task
from vpa.baselines.batch_rl import method_slug
from vpa.config import describe_difference, torch_device
from vpa.errors import SpecError, VpaError
from vpa.evaluate import report as report_mod
from vpa.evaluate.config import DEFAULT_METHODS as DEFAULT_METHODS  # re-exported
from vpa.evaluate.config import EvalConfig as EvalConfig  # re-exported
from vpa.evaluate.executions import read_outcome
from vpa.evaluate.methods import INVERSE_ONLY, VPA, Method, paper_planner
from vpa.evaluate.report import EXECUTIONS_DIR, Report, build_report, write_report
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


@dataclass(frozen=True)
class Job:
    """One execution to run: a task, a method, a hand-selection candidate (or -1)."""

    task: Task
    method: Method
    candidate: int = -1

    @property
    def episode_id(self) -> str:
        """``<task_id>-<method slug>[-k<K>]``."""
        tail = f"-k{self.candidate}" if self.candidate >= 0 else ""
        return f"{self.task.task_id}-{method_slug(self.method.name)}{tail}"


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


def act_config_for(domain: str, cfg: EvalConfig, method: Method, candidate: int) -> ActConfig:
    """The :class:`vpa.act.ActConfig` of one execution, before the models decide
    ``reconstruct_observation`` (:meth:`ActConfig.for_models`).

    Fields come from, in order: ``cfg.act``, the method (kind, planner: the method's or the
    paper's for the domain, selection, final approach), the seed, then the domain's profile
    for the settings left unset (:meth:`ActConfig.for_domain`).
    """
    act = cfg.act
    plan = act.plan.replace(seed=cfg.seed)
    if method.kind == VPA:
        select = f"index:{candidate}" if method.select == "hand" else method.select
        plan = plan.replace(planner=method.planner or paper_planner(domain) or plan.planner,
                            select=select)
        act = act.replace(final_approach=method.final)
    return act.replace(method=method.kind, plan=plan).for_domain(domain)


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


def jobs_of(suite: Suite, methods: Sequence[Method], hand_candidates: int) -> list[Job]:
    """Every execution of an evaluation, task by task."""
    out = []
    for task in suite.tasks:
        for m in methods:
            if m.select == "hand":
                # graph-frames makes one candidate (the recorded frames), whatever the noise
                n = 1 if m.planner == "graph-frames" else max(1, hand_candidates)
                out += [Job(task, m, k) for k in range(n)]
            else:
                out.append(Job(task, m))
    return out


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


class _Runner:
    """Loads what the methods need on first use and runs one job at a time."""

    def __init__(self, cfg: EvalConfig, executions: Path, domain: str) -> None:
        self.cfg = cfg
        self.executions = executions
        self.domain = domain
        self._models: Any = None
        self._data: dict[str, Any] = {}
        self.device = torch_device(cfg.device)

    def models(self) -> Any:
        from vpa.act.runs import Models

        if self._models is None:
            self._models = Models.load(self.cfg.cigan or None, self.cfg.inverse,
                                       self.cfg.classifier or None, device=self.device,
                                       goal_inverse=self.cfg.goal_inverse or None)
            self._models.check_domain(self.domain)
            if problem := self._models.tracker_mismatch():
                print(f"warning: {problem}", file=sys.stderr)
        return self._models

    def act_config(self, domain: str, method: Method, candidate: int) -> ActConfig:
        """The settings one execution runs with (the models decide the tracker's view)."""
        return act_config_for(domain, self.cfg, method, candidate).for_models(self.models())

    def hand_candidates(self) -> int:
        """Candidates per task of ``vpa:hand``: the plan samples (1 without noise)."""
        cigan = self.models().cigan
        if cigan is not None and cigan.config.z_dim == 0:
            return 1
        samples = self.cfg.act.plan.samples
        n = self.cfg.hand_candidates or samples
        if n > samples:
            raise SpecError(f"hand_candidates {n} exceeds the plans made per call "
                            f"(act.plan.samples {samples}); raise --set act.plan.samples={n}")
        return n

    def data(self, method: Method) -> Any:
        from vpa.baselines.batch_rl import BatchRLVariant, load_labelled

        if method.name not in self._data:
            variant = BatchRLVariant.parse(method.name)
            self._data[method.name] = load_labelled(
                self.cfg.dataset, variant, vae=self.cfg.vae or None, seed=self.cfg.seed,
                device=self.device)
        return self._data[method.name]

    def run(self, job: Job) -> Any:
        from vpa.act.loop import run_task
        from vpa.baselines.batch_rl import run_batch_rl

        extra = {"evaluation": {"method": job.method.name, "candidate": job.candidate,
                                "suite": job.task.suite}}
        if job.method.is_batch_rl:
            act = act_config_for(job.task.domain, self.cfg, Method(INVERSE_ONLY, INVERSE_ONLY),
                                 -1)
            return run_batch_rl(job.task, self.data(job.method), self.executions,
                                config=self.cfg.fqi, max_steps=act.budget,
                                episode_id=job.episode_id,
                                extra=extra)
        models = self.models()
        act = self.act_config(job.task.domain, job.method, job.candidate)
        return run_task(job.task, models, act, self.executions,
                        episode_id=job.episode_id, extra=extra)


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
    runner = _Runner(cfg, executions, suite.domain)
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
            _check_logged(result, job)
            wins += bool(result.success)
            bar.set_postfix_str(f"{job.task.task_id} {job.method.name} "
                                f"success {wins}/{i + 1}")
            bar.update(1)
    report = build_report(out)
    paths = write_report(report, out, figure=cfg.figure) if cfg.report else {}
    return EvalResult(report, len(todo), len(jobs) - len(todo), time.perf_counter() - t0, paths,
                      configurations)


def _check_logged(result: Any, job: Job) -> None:
    """The episode says what the run returned (the tables are computed from the episode)."""
    from vpa.errors import LogReadError

    o = read_outcome(result.path)
    same = (o.success == result.success and o.steps == result.steps
            and o.task_id == job.task.task_id
            and math.isclose(o.final_distance, result.final_distance, rel_tol=1e-9,
                             abs_tol=1e-12))
    if not same:
        raise LogReadError(f"{result.path}: the episode says success={o.success}, steps="
                           f"{o.steps}, final distance {o.final_distance} for "
                           f"{o.task_id}; the run returned {result.success}, {result.steps}, "
                           f"{result.final_distance} for {job.task.task_id}")
