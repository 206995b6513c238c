"""A plan is a log: the plan messages of an execution episode, and the plan file itself.

:func:`log_plan` writes one planning step the way execution episodes do (the convention of
:mod:`vpa.replay`): a ``replan`` event naming the adopted plan, its waypoint images on
``/plan/image`` with a ``/plan/latent`` each (same step, waypoint order), and ``/plan/score``
for every candidate considered. The act loop and :class:`vpa.act.execution_log.ExecutionLog` use it.

``vpa plan ... --out plan.mcap`` writes a *plan file*: an ``execution``-stream episode
(source ``plan``) with no observations beyond the start, so ``vpa replay plan.mcap`` shows it
before anything moves. At step 0 it holds

- ``/observation/image`` the start image (and ``/state`` its ground-truth state, when the
  start came from an episode that logs one), ``/observation/context`` the context if any;
- ``/goal/image`` the goal image;
- the plan messages of :func:`log_plan` (candidate ``k`` has plan id ``k``; the ``replan``
  event names the selected one);

and in ``facts.extra``: ``plan`` (the resolved :class:`PlanConfig`, the selected id, the
encodings' errors, A* counters, timings, the selected candidate's noise), ``models`` (each run
directory's path and dataset ``index_hash``), ``start`` and ``goal`` (where the images came
from, their states and scene seeds). :func:`read_plan_file` reads it back for ``vpa act
--plan``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vpa.constants import (
    EPISODE_SUFFIX,
    STREAM_EXECUTION,
    TOPIC_CONTEXT,
    TOPIC_GOAL_IMAGE,
    TOPIC_PLAN_IMAGE,
)
from vpa.errors import PlanError, VpaError
from vpa.images import check_image
from vpa.log import EpisodeFacts, EpisodeReader, EpisodeWriter
from vpa.plan.encode import Encoding
from vpa.plan.planner import Candidate, PlanConfig, PlanResult
from vpa.plan.start_goal import ImageSource

EVENT_REPLAN = "replan"  # the names the replay reads (vpa.replay.execution)
SOURCE_PLAN = "plan"


def log_plan(writer: EpisodeWriter, step: int, first_id: int, result: PlanResult,
             detail: Mapping[str, Any] | None = None) -> int:
    """Write one planning step: every candidate's scores, the selected plan's waypoints.

    Args:
        writer: an open episode writer.
        step: the step the plan is made at (waypoint i images step ``step + i``).
        first_id: plan id of candidate 0; candidate k gets ``first_id + k``.
        result: the planner's result.
        detail: more JSON detail for the ``replan`` event.

    Returns:
        The plan id of the selected candidate.
    """
    adopted = first_id + result.chosen
    plan = result.plan
    writer.event(step, EVENT_REPLAN, {
        "plan": adopted, "planner": result.planner, "candidates": len(result.candidates),
        "waypoints": plan.waypoints, "encode_error": {"start": result.start.error,
                                                     "goal": result.goal.error},
        "noise": plan.noise.tolist(), "search": dict(result.search), **(detail or {})})
    for i in range(len(plan.latents)):
        writer.image(step, plan.images[i], TOPIC_PLAN_IMAGE)
        writer.plan_latent(step, adopted, i, plan.latents[i])
    for k, cand in enumerate(result.candidates):
        for name, value in cand.scores.items():
            writer.plan_score(step, first_id + k, name, value)
    return adopted


def plan_summary(result: PlanResult, config: PlanConfig) -> dict[str, Any]:
    """JSON-able facts of a planning call (settings, selection, encodings, search, timing)."""
    return {"config": config.to_dict(), "chosen": result.chosen,
            "candidates": len(result.candidates), "waypoints": result.plan.waypoints,
            "encoding": {"start": result.start.to_dict(), "goal": result.goal.to_dict()},
            "noise": result.plan.noise.tolist(), "search": dict(result.search),
            "timings": dict(result.timings),
            "scores": [c.scores for c in result.candidates]}


def write_plan_file(out: str | Path, result: PlanResult, config: PlanConfig, *,
                    start: ImageSource, goal: ImageSource, context: np.ndarray | None,
                    domain: str, models: Mapping[str, Any]) -> Path:
    """Write a plan file (see the module docstring).

    Args:
        out: the file, ``NAME.mcap`` (refused if it exists).
        result: the plan.
        config: the settings that made it.
        start: the start image and what is known about it.
        goal: the goal image and what is known about it.
        context: the context image used, if any.
        domain: the domain name.
        models: provenance of the models (``Models.provenance``).

    Returns:
        The path written.

    Raises:
        PlanError: ``out`` does not end in ``.mcap``.
        LogWriteError: the file exists or cannot be written.
    """
    path = Path(out)
    if not path.name.endswith(EPISODE_SUFFIX) or len(path.name) <= len(EPISODE_SUFFIX):
        raise PlanError(f"{out}: a plan file is an episode; name it NAME{EPISODE_SUFFIX}")
    path.parent.mkdir(parents=True, exist_ok=True)
    with_state = start.state is not None
    facts = EpisodeFacts(
        episode_id=path.name[: -len(EPISODE_SUFFIX)], stream=STREAM_EXECUTION, domain=domain,
        source=SOURCE_PLAN, spec_name="plan", seed=config.seed, env_params=start.env_params,
        state_names=start.state_names if with_state else (),
        image_shape=tuple(result.plan.images.shape[1:]),
        extra={"plan": plan_summary(result, config), "models": dict(models),
               "start": start.describe(), "goal": goal.describe()})
    channels = int(result.plan.images.shape[3])
    with EpisodeWriter(path.parent, facts) as writer:
        writer.image(0, check_image(start.image, channels, "start image"))
        if with_state and start.state is not None:
            writer.state(0, start.state)
        if context is not None:
            writer.image(0, check_image(context, channels, "context"), TOPIC_CONTEXT)
        writer.image(0, check_image(goal.image, channels, "goal image"), TOPIC_GOAL_IMAGE)
        log_plan(writer, 0, 0, result)
    return path


@dataclass
class PlanFile:
    """A plan file read back.

    Attributes:
        path: the file.
        facts: its episode facts (``extra`` holds the plan's provenance).
        start_image: uint8 (64, 64, C).
        goal_image: uint8 (64, 64, C).
        context: the context image, or None.
        result: the selected plan as a one-candidate :class:`PlanResult`.
        start: ``facts.extra["start"]`` (spec, path, step, state, reset_seed, domain).
        goal: ``facts.extra["goal"]``.
    """

    path: Path
    facts: EpisodeFacts
    start_image: np.ndarray
    goal_image: np.ndarray
    context: np.ndarray | None
    result: PlanResult
    start: dict[str, Any]
    goal: dict[str, Any]


def read_plan_file(path: str | Path) -> PlanFile:
    """Read a plan file written by :func:`write_plan_file`.

    Raises:
        PlanError: not a plan file, or it lacks the selected plan's waypoints.
    """
    try:
        ep = EpisodeReader(path)
    except VpaError as exc:
        raise PlanError(f"{path}: {exc}") from exc
    if ep.facts.source != SOURCE_PLAN or "plan" not in ep.facts.extra:
        raise PlanError(f"{path}: not a plan file (source {ep.facts.source!r}); make one with "
                        "`vpa plan ... --out plan.mcap`")
    info = ep.facts.extra["plan"]
    adopted = next((e.detail.get("plan") for e in ep.events() if e.kind == EVENT_REPLAN), None)
    rows = sorted((index, lat) for step, pid, index, lat in ep.plan_latents() if pid == adopted)
    _, images = ep.frames(TOPIC_PLAN_IMAGE)
    if not rows or len(images) != len(rows):
        raise PlanError(f"{path}: the selected plan {adopted} has {len(rows)} latents and "
                        f"{len(images)} images; the file is incomplete")
    latents = np.stack([lat for _, lat in rows]).astype(np.float32)
    _, starts = ep.frames()
    _, goals = ep.frames(TOPIC_GOAL_IMAGE)
    if len(starts) == 0 or len(goals) == 0:
        raise PlanError(f"{path}: a plan file needs its start and goal images")
    scores = {name: value for _, pid, name, value in ep.plan_scores() if pid == adopted}
    k = len(latents) - 1
    noise = np.asarray(info.get("noise", []), dtype=np.float32)
    cand = Candidate(latents=latents, images=images, noise=noise,
                     classifier=np.zeros(k), objects=np.zeros(k), transitions=np.zeros(k),
                     scores=scores)
    enc = info.get("encoding", {})
    result = PlanResult(
        candidates=[cand], chosen=0,
        start=_encoding(enc.get("start", {}), latents[0], noise, images[0]),
        goal=_encoding(enc.get("goal", {}), latents[-1], noise, images[-1]),
        planner=str(info.get("config", {}).get("planner", "")), search=info.get("search", {}),
        timings=info.get("timings", {}))
    return PlanFile(path=Path(path), facts=ep.facts, start_image=starts[0], goal_image=goals[0],
                    context=ep.context(), result=result, start=ep.facts.extra.get("start", {}),
                    goal=ep.facts.extra.get("goal", {}))


def _encoding(d: Mapping[str, Any], latent: np.ndarray, noise: np.ndarray,
              image: np.ndarray) -> Encoding:
    return Encoding(latent=latent, noise=noise, error=float(d.get("error", 0.0)),
                    q_error=float(d.get("q_error", 0.0)), image=image)

