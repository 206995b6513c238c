"""One evaluation job, what it runs with and how it is run: :class:`Job` (a task, a method,
a hand-selection candidate), :func:`jobs_of` (every job of an evaluation),
:func:`act_config_for` (the settings of one execution), :class:`JobRunner` (the models loaded
once, one job at a time) and :func:`check_logged` (the episode says what the run returned).
Used alike by :func:`vpa.evaluate.run.evaluate` in this process and by the backend path
(:mod:`vpa.evaluate.distributed`)."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vpa.act.config import ActConfig
from vpa.act.task import Task
from vpa.baselines.batch_rl import method_slug
from vpa.config import torch_device
from vpa.errors import SpecError
from vpa.evaluate.config import EvalConfig
from vpa.evaluate.executions import read_outcome
from vpa.evaluate.methods import INVERSE_ONLY, VPA, Method, paper_planner
from vpa.evaluate.suites import Suite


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


class JobRunner:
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


def check_logged(result: Any, job: Job) -> None:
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
