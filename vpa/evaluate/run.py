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

Settings per domain (:data:`DOMAIN_ACT`) over :class:`vpa.act.ActConfig`'s defaults: the
paper's planner (interpolation for the blocks, A* for the rope) and a step budget sized to
the domain's step length; ``act`` overrides them for every domain. Inverse-only and batch RL
run under the same ``max_steps``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vpa.act.task import Task
from vpa.baselines.batch_rl import method_slug
from vpa.config import known_fields
from vpa.errors import SpecError
from vpa.evaluate.executions import read_outcome
from vpa.evaluate.methods import DEFAULT_PLANNER, INVERSE_ONLY, VPA, Method, parse_methods
from vpa.evaluate.report import EXECUTIONS_DIR, Report, build_report, write_report
from vpa.evaluate.suites import Suite, load_suite
from vpa.log.dataset import list_episodes, list_partials

EVAL_JSON = "eval.json"
ABORTED_DIR = "aborted"

DOMAIN_ACT: dict[str, dict[str, Any]] = {
    "two-block": {"planner": "interpolate", "waypoints": 16, "steps_per_waypoint": 2,
                  "max_steps": 60},
    "block-wall": {"planner": "interpolate", "waypoints": 16, "steps_per_waypoint": 3,
                   "max_steps": 120},
    "rope-static": {"planner": "astar", "steps_per_waypoint": 2, "max_steps": 40},
    "rope-moving": {"planner": "astar", "steps_per_waypoint": 2, "max_steps": 40},
}
"""ActConfig fields per domain (block-wall moves 0.05 per axis and step, two-block 0.15 and
one block at a time, the rope a whole drag: budgets of a few times the straight path)."""

# Fields a rerun may change: they decide which executions exist, not how one runs.
_RESUMABLE = ("methods", "tasks", "report", "figure", "device", "threads")
# Runs a rerun may name when the first run did not (a method added later may need them).
_ADDABLE = ("cigan", "inverse", "classifier", "vae", "dataset")


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation run.

    Attributes:
        suite: a suite file or kind (``two-block``, ``block-wall``, ``rope-static``,
            ``rope-moving``; see :mod:`vpa.evaluate.suites`).
        methods: method names (:mod:`vpa.evaluate.methods`), e.g. ``("vpa",
            "inverse-only", "batch-rl:positions,real-r,2k")``.
        out: the run folder.
        cigan / inverse / classifier: run directories of the models (``vpa train``);
            ``vpa`` needs the CIGAN and the inverse model, ``inverse-only`` the inverse model.
        goal_inverse: a second inverse-model run that acts toward the real goal image
            (``inverse-only`` and the final approach of ``vpa+final``); ``inverse`` then
            tracks the plans' waypoints ("" : ``inverse`` does both).
        vae: the VAE run of the image batch-RL variants.
        dataset: the labelled dataset batch RL learns from.
        tasks: the first N tasks of the suite (0: all).
        hand_candidates: candidate plans executed per task by ``vpa:hand`` (0: every one
            the planner makes, ``n_plan_samples``; 1 for a model without noise).
        act: ActConfig fields over the domain's defaults (:data:`DOMAIN_ACT`).
        rl_preset: the FQI schedule preset (``debug``, ``small``, ``paper``).
        rl: FQIConfig fields over the preset.
        seed: seeds planning and the batch-RL fits (the same for every task).
        device: where the models run.
        threads: torch CPU threads (0: torch's default).
        report: write ``report.{json,md}`` at the end.
        figure: draw ``report.png`` too.
    """

    suite: str
    methods: tuple[str, ...]
    out: str
    cigan: str = ""
    inverse: str = ""
    classifier: str = ""
    goal_inverse: str = ""
    vae: str = ""
    dataset: str = ""
    tasks: int = 0
    hand_candidates: int = 0
    act: dict[str, Any] = field(default_factory=dict)
    rl_preset: str = "small"
    rl: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    device: str = "cpu"
    threads: int = 0
    report: bool = True
    figure: bool = True

    def __post_init__(self) -> None:
        problems = []
        if self.tasks < 0:
            problems.append(f"tasks must be >= 0 (0: all), got {self.tasks}")
        if self.hand_candidates < 0:
            problems.append(f"hand_candidates must be >= 0, got {self.hand_candidates}")
        owned = sorted(set(self.act) & {"method", "select", "seed"})
        if owned:
            problems.append(f"act {owned}: set by the method and the seed, not per run")
        if problems:
            raise SpecError("eval config: " + "; ".join(problems))
        methods = parse_methods(list(self.methods))
        needs = {"cigan": any(m.kind == VPA for m in methods),
                 "inverse": any(m.kind in (VPA, INVERSE_ONLY) for m in methods),
                 "dataset": any(m.is_batch_rl for m in methods)}
        missing = [k for k, need in needs.items() if need and not getattr(self, k)]
        if missing:
            raise SpecError(f"eval config: methods {[m.name for m in methods]} need "
                            + ", ".join(f"--{k} RUN" if k != "dataset" else "--dataset DIR"
                                        for k in missing))

    @property
    def parsed_methods(self) -> list[Method]:
        """The methods, parsed and expanded."""
        return parse_methods(list(self.methods))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict of every field."""
        d = dataclasses.asdict(self)
        d["methods"] = list(self.methods)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EvalConfig:
        """Build from :meth:`to_dict` output; unknown keys raise SpecError."""
        values = known_fields(cls, data, "eval config")
        values["methods"] = tuple(values.get("methods", ()))
        return cls(**values)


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
    """

    report: Report
    ran: int
    skipped: int
    seconds: float
    paths: dict[str, Path] = field(default_factory=dict)


def act_config_for(domain: str, cfg: EvalConfig, method: Method, candidate: int,
                   model_defaults: Mapping[str, Any] | None = None) -> Any:
    """The :class:`vpa.act.ActConfig` of one execution.

    Fields come from, in order: the domain's defaults (:data:`DOMAIN_ACT`), what the models
    ask for (``model_defaults``: a tracker trained on the CIGAN's image pairs tracks from
    G's image of the observation), ``cfg.act``, then the method.
    """
    from vpa.act.loop import ActConfig

    values: dict[str, Any] = {"planner": DEFAULT_PLANNER.get(domain, "interpolate")}
    values.update(DOMAIN_ACT.get(domain, {}))
    values.update(model_defaults or {})
    values.update(cfg.act)
    values["method"] = method.kind
    values["seed"] = cfg.seed
    if method.kind == VPA:
        if method.planner:
            values["planner"] = method.planner
        values["select"] = f"index:{candidate}" if method.select == "hand" else method.select
        if method.final:
            values["final_approach"] = True
    return ActConfig.from_dict(values)


def _check_resume(out: Path, cfg: EvalConfig) -> None:
    saved_path = out / EVAL_JSON
    if not saved_path.is_file():
        return
    saved = json.loads(saved_path.read_text())
    mine = cfg.to_dict()
    for f in dataclasses.fields(EvalConfig):  # a field added since then has its default
        if f.default is not dataclasses.MISSING:
            saved.setdefault(f.name, f.default)
    differ = sorted(k for k in mine if k not in _RESUMABLE and saved.get(k) != mine[k]
                    and not (k in _ADDABLE and not saved.get(k)))
    if differ:
        raise SpecError(f"{out} holds an evaluation with another config ({', '.join(differ)} "
                        f"differ: {[(k, saved.get(k), mine[k]) for k in differ]}); resume with "
                        "the same settings (methods and --tasks may change) or choose another "
                        "--out")


def _write_config(out: Path, cfg: EvalConfig, suite: Suite) -> None:
    """Save the config; ``methods`` accumulates over reruns (the folder holds them all)."""
    merged = cfg.to_dict()
    saved_path = out / EVAL_JSON
    if saved_path.is_file():
        saved = json.loads(saved_path.read_text())
        merged["methods"] = list(dict.fromkeys([*saved.get("methods", []), *cfg.methods]))
    merged["suite_name"] = suite.name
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
        self.model_defaults: dict[str, Any] = {}

    def models(self) -> Any:
        from vpa.act.runs import Models

        if self._models is None:
            self._models = Models.load(self.cfg.cigan or None, self.cfg.inverse,
                                       self.cfg.classifier or None, device=self.cfg.device,
                                       goal_inverse=self.cfg.goal_inverse or None)
            self._models.check_domain(self.domain)
            from vpa.act.runs import tracker_defaults

            self.model_defaults = tracker_defaults(self._models, self.cfg.act)
        return self._models

    def hand_candidates(self) -> int:
        """Candidates per task of ``vpa:hand``: the plan samples (1 without noise)."""
        from vpa.act.loop import ActConfig

        cigan = self.models().cigan
        if cigan is not None and cigan.config.z_dim == 0:
            return 1
        samples = int(self.cfg.act.get("n_plan_samples", ActConfig().n_plan_samples))
        n = self.cfg.hand_candidates or samples
        if n > samples:
            raise SpecError(f"hand_candidates {n} exceeds the plans made per call "
                            f"(n_plan_samples {samples}); raise --set n_plan_samples={n}")
        return n

    def data(self, method: Method) -> Any:
        from vpa.baselines.batch_rl import BatchRLVariant, load_labelled

        if method.name not in self._data:
            variant = BatchRLVariant.parse(method.name)
            self._data[method.name] = load_labelled(
                self.cfg.dataset, variant, vae=self.cfg.vae or None, seed=self.cfg.seed,
                device=self.cfg.device)
        return self._data[method.name]

    def run(self, job: Job) -> Any:
        from vpa.act.loop import run_task
        from vpa.baselines.batch_rl import FQIConfig, run_batch_rl

        extra = {"evaluation": {"method": job.method.name, "candidate": job.candidate,
                                "suite": job.task.suite}}
        if job.method.is_batch_rl:
            act = act_config_for(job.task.domain, self.cfg, Method(INVERSE_ONLY, INVERSE_ONLY),
                                 -1)
            fqi = FQIConfig.preset(self.cfg.rl_preset, **{"seed": self.cfg.seed, **self.cfg.rl})
            return run_batch_rl(job.task, self.data(job.method), self.executions, config=fqi,
                                max_steps=act.max_steps, episode_id=job.episode_id,
                                extra=extra)
        models = self.models()
        act = act_config_for(job.task.domain, self.cfg, job.method, job.candidate,
                             self.model_defaults)
        return run_task(job.task, models, act, self.executions,
                        episode_id=job.episode_id, extra=extra)


def evaluate(cfg: EvalConfig, *, progress: bool | None = None) -> EvalResult:
    """Run a suite with every method (skipping executions already logged), then report.

    Args:
        cfg: the evaluation.
        progress: show a progress bar on stderr (None: only on a terminal).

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
    wins = 0
    with tqdm(total=len(jobs), initial=len(jobs) - len(todo), unit="run",
              desc=f"eval {suite.name}", file=sys.stderr, disable=None if progress is None
              else not progress, dynamic_ncols=True) as bar:
        for i, job in enumerate(todo):
            bar.set_postfix_str(f"{job.task.task_id} {job.method.name}", refresh=True)
            result = runner.run(job)
            _check_logged(result, job)
            wins += bool(result.success)
            bar.set_postfix_str(f"{job.task.task_id} {job.method.name} "
                                f"success {wins}/{i + 1}")
            bar.update(1)
    report = build_report(out)
    paths = write_report(report, out, figure=cfg.figure) if cfg.report else {}
    return EvalResult(report, len(todo), len(jobs) - len(todo), time.perf_counter() - t0, paths)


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
