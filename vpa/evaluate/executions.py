"""Execution episodes → outcomes: the one projection every table is computed from.

An execution episode (written by the act loop or the batch-RL baseline) says everything an
evaluation needs (:mod:`vpa.replay` describes the convention):

- ``facts.extra``: ``task`` (:class:`vpa.act.task.Task` as a dict), ``method``,
  ``act_config`` (its ``select`` and ``planner``), ``models``;
- an ``/event`` of kind ``done`` with ``{"success", "final_distance", "steps", "reason"}``;
- ``replan`` events (one per adopted plan) with the plan's images on ``/plan/image``;
- per-step ``distance`` events.

:func:`read_outcome` turns one file into an :class:`Outcome`; :func:`read_outcomes` a folder.
An episode without a ``done`` event (a killed run, recovered) is kept, marked incomplete, with
its last measured distance. Nothing else is read: delete every table, rebuild, same numbers.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vpa import domains
from vpa.constants import STREAM_EXECUTION, TOPIC_PLAN_IMAGE
from vpa.errors import LogReadError
from vpa.evaluate.methods import outcome_label
from vpa.log.dataset import list_episodes, list_partials
from vpa.log.reader import EpisodeReader
from vpa.log.schema import decode_image_msg, decode_png
from vpa.plan.checks import PlausibilityConfig, check_plan

EVENT_DONE = "done"
EVENT_REPLAN = "replan"
EVENT_DISTANCE = "distance"
DEFAULT_PLAUSIBILITY = PlausibilityConfig()


@dataclass(frozen=True)
class Outcome:
    """What one execution achieved, read from its episode.

    Attributes:
        episode_id / file / sha256: the episode (file name within its folder, content hash).
        suite / task_id / domain: the task executed.
        method: as logged (``vpa``, ``inverse-only``, ``batch-rl:...``).
        label: the table row it belongs to (:func:`vpa.evaluate.methods.outcome_label`).
        candidate: K of a ``select = index:K`` execution (a hand-selection candidate), else -1.
        planner / select: from the act config ('' when not logged).
        success / final_distance / steps / reason: from the ``done`` event.
        start_distance: the first measured distance to the goal (NaN when none was logged).
        plans: adopted plans (``replan`` events).
        seconds: wall time between the first and last message.
        complete: the episode has a ``done`` event and a complete status.
        plan_check: rope only: plausibility of the first plan (None elsewhere or without one).
        details: method-specific facts (batch RL: transitions used ...).
    """

    episode_id: str
    file: str
    sha256: str
    suite: str
    task_id: str
    domain: str
    method: str
    label: str
    candidate: int
    planner: str
    select: str
    success: bool
    final_distance: float
    start_distance: float
    steps: int
    reason: str
    plans: int
    seconds: float
    complete: bool
    plan_check: dict[str, Any] | None = None
    details: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able (NaN as None)."""
        out = asdict(self)
        for k in ("final_distance", "start_distance"):
            if not math.isfinite(out[k]):
                out[k] = None
        return out

    @property
    def plausible(self) -> bool | None:
        """The first plan passed the plausibility checks (None: not checked)."""
        return None if self.plan_check is None else bool(self.plan_check["plausible"])


def _file_sha256(path: Path) -> str:
    with path.open("rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def first_plan_images(reader: EpisodeReader) -> tuple[int, list[np.ndarray]]:
    """(step, waypoint images) of the first adopted plan; (-1, []) when there is none."""
    replan_steps = sorted(e.step for e in reader.events() if e.kind == EVENT_REPLAN)
    msgs = reader.messages(TOPIC_PLAN_IMAGE)
    if not msgs:
        return -1, []
    step = replan_steps[0] if replan_steps else min(m.step for m in msgs)
    c = reader.facts.image_shape[2]
    at = [m for m in msgs if m.step == step]
    if len(at) <= 1 and not replan_steps:
        # one waypoint image per step (tolerated variant): the plan is every image until the
        # next plan; without replan events, all of them.
        at = msgs
    return step, [decode_png(decode_image_msg(m.data).data, c) for m in at]


def read_outcome(path: str | Path, *, plausibility: PlausibilityConfig = DEFAULT_PLAUSIBILITY,
                 threshold: Callable[[str, dict[str, Any]], float] | None = None) -> Outcome:
    """The outcome of one execution episode.

    Args:
        path: the episode file.
        plausibility: tolerances of the rope's plan checks.
        threshold: the success radius of a (domain, env_params) when the episode has no
            ``done`` event (default: :func:`success_threshold`).

    Raises:
        LogReadError: not an execution episode, or it lacks the task.
    """
    p = Path(path)
    reader = EpisodeReader(p)
    facts = reader.facts
    if facts.stream != STREAM_EXECUTION:
        raise LogReadError(f"{p}: a {facts.stream!r} episode, not an execution; `vpa report` "
                           "reads the executions folder of an evaluation run")
    extra = facts.extra
    task = extra.get("task")
    if not isinstance(task, dict) or "task_id" not in task:
        raise LogReadError(f"{p}: facts.extra has no task (keys: {sorted(extra)}); not written by "
                           "the act loop or the batch-RL baseline")
    method = str(extra.get("method", ""))
    cfg = act_settings(extra.get("act_config"))
    select = str(cfg.get("select", ""))
    planner = str(cfg.get("planner", ""))
    domain = str(task.get("domain", facts.domain))
    approach = bool(cfg.get("final_approach", False))
    label, candidate = outcome_label(method, select, planner, domain, approach)

    events = reader.events()
    done = next((e for e in reversed(events) if e.kind == EVENT_DONE), None)
    dist = [d for e in events if e.kind == EVENT_DISTANCE
            if (d := _number(e.detail.get("distance"))) is not None]
    start_distance = dist[0] if dist else float("nan")
    plans = sum(1 for e in events if e.kind == EVENT_REPLAN)
    if done is not None:
        final = _number(done.detail.get("final_distance"))
        final_distance = final if final is not None else (dist[-1] if dist else float("nan"))
        success = bool(done.detail.get("success", False))
        steps_value = done.detail.get("steps", done.step)
        steps = int(steps_value) if isinstance(steps_value, int | float) else int(done.step)
        reason = str(done.detail.get("reason", ""))
    else:
        final_distance = dist[-1] if dist else float("nan")
        radius = (threshold or success_threshold)(domain, dict(task.get("env_params") or {}))
        success = bool(dist) and final_distance < radius
        steps = max(reader.steps - 1, 0)
        reason = "incomplete"
    first, last = reader.time_span_ns

    check = None
    profile = domains.find(domain)
    if profile is not None and profile.plan_checks:
        _, images = first_plan_images(reader)
        if images:
            start = next(reader.iter_images(), (0, None))[1]
            if start is not None:
                check = check_plan(images, start, reader.context(), plausibility).summary()
    details: dict[str, Any] = {}
    if isinstance(cfg, dict):
        for key in ("transitions", "available_transitions"):
            if key in (cfg.get("data") or {}):
                details[key] = cfg["data"][key]
        if isinstance(cfg.get("fit_seconds"), int | float):
            details["fit_seconds"] = cfg["fit_seconds"]
        details.update(_how_it_ran(cfg, extra.get("models")))
    return Outcome(
        episode_id=facts.episode_id, file=p.name, sha256=_file_sha256(p),
        suite=str(task.get("suite", "")) or domain, task_id=str(task["task_id"]),
        domain=domain, method=method, label=label, candidate=candidate, planner=planner,
        select=select, success=success, final_distance=float(final_distance),
        start_distance=float(start_distance), steps=steps, reason=reason, plans=plans,
        seconds=(last - first) / 1e9, complete=done is not None and reader.status == "complete",
        plan_check=check, details=details)


def act_settings(logged: Any) -> dict[str, Any]:
    """An episode's logged act config as one flat table: the planner's settings (``plan``)
    beside the execution's, ``reconstruct_observation`` as true/false; older episodes logged
    them flat already."""
    if not isinstance(logged, dict):
        return {}
    out = dict(logged)
    plan = out.pop("plan", None)
    if isinstance(plan, dict):
        out.update({k: v for k, v in plan.items() if k in ("planner", "select", "samples",
                                                           "waypoints", "seed")})
    if out.get("reconstruct_observation") in ("on", "off"):
        out["reconstruct_observation"] = out["reconstruct_observation"] == "on"
    return out


RAN_WITH = ("plan_tracker", "goal_tracker", "reconstruct_observation", "steps_per_waypoint",
            "max_steps", "stop_at_success")
"""What an execution ran with, as the report lists it per method (``details``):
``plan_tracker`` the inverse-model run that tracked the plan's waypoints (VPA),
``goal_tracker`` the one that acted toward the real goal image (inverse-only, the final
approach), then act settings."""


def _how_it_ran(cfg: dict[str, Any], models: Any) -> dict[str, Any]:
    """The :data:`RAN_WITH` facts an act episode records (none for other episodes)."""
    method = cfg.get("method")
    if method not in ("vpa", "inverse-only") or not isinstance(models, dict):
        return {}
    runs = {role: Path(str(m["path"])).name for role in ("inverse", "goal_inverse")
            if isinstance(m := models.get(role), dict) and m.get("path")}
    out: dict[str, Any] = {}
    vpa = method == "vpa"
    if vpa and "inverse" in runs:
        out["plan_tracker"] = runs["inverse"]
    if (not vpa or cfg.get("final_approach")) and (runs.get("goal_inverse") or
                                                    runs.get("inverse")):
        out["goal_tracker"] = runs.get("goal_inverse") or runs["inverse"]
    keys = RAN_WITH[2:] if vpa else ("max_steps", "stop_at_success")
    for key in keys:
        if key in cfg and isinstance(cfg[key], bool | int):
            out[key] = cfg[key]
    return out


_THRESHOLDS: dict[str, float] = {}


def success_threshold(domain: str, env_params: dict[str, Any]) -> float:
    """The success radius of a domain (its config's ``success_threshold_m``)."""
    if "success_threshold_m" in env_params:
        return float(env_params["success_threshold_m"])
    if domain not in _THRESHOLDS:
        from vpa.sim import make_env

        with make_env(domain) as env:
            _THRESHOLDS[domain] = env.success_threshold_m
    return _THRESHOLDS[domain]


@dataclass
class Executions:
    """Every outcome of a folder, and what could not be read.

    Attributes:
        folder: the executions folder.
        outcomes: sorted by (suite, task, label, candidate, episode id).
        skipped: ``file: why`` of every episode that could not be read as an execution.
        partials: unfinished recordings (``.partial``), not counted.
    """

    folder: Path
    outcomes: list[Outcome]
    skipped: list[str]
    partials: list[str]

    @property
    def sha256(self) -> str:
        """A hash over the episodes read (file name and content hash, in order)."""
        h = hashlib.sha256(b"vpa-executions-1\n")
        for o in sorted(self.outcomes, key=lambda o: o.file):
            h.update(f"{o.file} {o.sha256}\n".encode())
        return h.hexdigest()


def sort_key(o: Outcome) -> tuple[str, str, str, int, str]:
    """The order outcomes are listed in."""
    return (o.suite, o.task_id, o.label, o.candidate, o.episode_id)


def read_outcomes(folder: str | Path, *, plausibility: PlausibilityConfig = DEFAULT_PLAUSIBILITY,
                  progress: Callable[[int], None] | None = None) -> Executions:
    """The outcomes of every execution episode in ``folder``.

    Raises:
        DatasetError: ``folder`` is not a directory.
    """
    files = list_episodes(folder)
    outcomes, skipped = [], []
    for f in files:
        try:
            outcomes.append(read_outcome(f, plausibility=plausibility))
        except LogReadError as exc:
            skipped.append(f"{f.name}: {exc}")
        if progress is not None:
            progress(1)
    outcomes.sort(key=sort_key)
    return Executions(Path(folder), outcomes, skipped, [q.name for q in list_partials(folder)])
