"""Execution episodes: the imagined plan placed beside the executed frames.

The conventions an execution episode follows (the act loop writes them; see also
:mod:`vpa.replay`):

- Every plan the loop adopts, the first one included, is announced by an ``/event`` of kind
  ``replan`` with detail ``{"plan": <id>}`` at the step it is made. Plan ids are integers,
  unique within the episode, increasing.
- The plan itself is logged at that same step ``t``: its waypoint images on ``/plan/image``
  in waypoint order, and for each one a ``/plan/latent`` message ``(step=t, plan=<id>,
  index=i)`` in the same order. Waypoint ``i`` is the imagined observation of step ``t + i``
  (waypoint 0 is the current observation as the model sees it). Replay pairs the k-th image
  of step ``t`` with the k-th latent of step ``t``; without latents it uses image order and
  the ``replan`` event of that step for the plan id.
  (A loop that instead logs one waypoint image per step, at the step it is tracked, is
  understood too: when a plan's images have different steps they are kept at their steps.)
- ``/plan/score`` messages carry the score(s) of each plan considered at step ``t``; the
  scores of adopted plans (those named by ``replan`` events, or that have images) are plotted
  as ``plan/score/<name>``, the others as ``plan/candidates/<name>``.
- Distance to the goal: an ``/event`` of kind ``distance`` with detail
  ``{"distance": <float>}`` every step (plotted as ``distance``, not printed in the log).
- The goal image on ``/goal/image`` (usually once, at step 0).

A plan is shown until the next adopted plan starts: waypoints of a superseded plan at or after
the step of its successor are not drawn (they are still in the episode file).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from vpa.constants import TOPIC_PLAN_IMAGE, TOPIC_PLAN_SCORE
from vpa.log.reader import EpisodeReader, Event
from vpa.log.schema import decode_image_msg

EVENT_REPLAN = "replan"
EVENT_DISTANCE = "distance"


@dataclass
class PlanFrames:
    """The plan images of an execution as they will be shown.

    Attributes:
        steps: the step each image is shown at (N,), sorted.
        log_times_ns: log time of each image's message (N,).
        blobs: the encoded images (N).
        plan_ids / waypoints: the plan and waypoint index of each image (N,).
        plans: ids of the plans drawn, by start step.
        dropped: images not drawn (superseded waypoints, duplicate plans).
        warnings: what did not follow the convention.
    """

    steps: np.ndarray
    log_times_ns: np.ndarray
    blobs: list[bytes]
    plan_ids: np.ndarray
    waypoints: np.ndarray
    plans: list[int] = field(default_factory=list)
    dropped: int = 0
    warnings: list[str] = field(default_factory=list)


def replans(events: list[Event]) -> list[tuple[int, int | None, int]]:
    """(step, plan id or None, log time) of every ``replan`` event."""
    out = []
    for e in events:
        if e.kind != EVENT_REPLAN:
            continue
        plan = e.detail.get("plan")
        ok = isinstance(plan, int) and not isinstance(plan, bool)
        out.append((e.step, plan if ok else None, e.log_time_ns))
    return out


def distances(events: list[Event]) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Steps, log times and values of the ``distance`` events; and how many were malformed."""
    steps, times, values, bad = [], [], [], 0
    for e in events:
        if e.kind != EVENT_DISTANCE:
            continue
        d = e.detail.get("distance")
        if isinstance(d, int | float) and not isinstance(d, bool) and np.isfinite(d):
            steps.append(e.step)
            times.append(e.log_time_ns)
            values.append(float(d))
        else:
            bad += 1
    return (np.asarray(steps, dtype=np.int64), np.asarray(times, dtype=np.int64),
            np.asarray(values, dtype=np.float64), bad)


def plan_frames(reader: EpisodeReader, events: list[Event]) -> PlanFrames:
    """Place the ``/plan/image`` frames of an execution on the step timeline."""
    images = reader.messages(TOPIC_PLAN_IMAGE)
    out = PlanFrames(np.zeros(0, np.int64), np.zeros(0, np.int64), [], np.zeros(0, np.int64),
                     np.zeros(0, np.int64))
    if not images:
        return out
    latents_at: dict[int, list[tuple[int, int]]] = defaultdict(list)
    for step, plan, index, _ in reader.plan_latents():
        latents_at[step].append((plan, index))
    replan_at = {s: p for s, p, _ in replans(events) if p is not None}
    images_at: dict[int, list[int]] = defaultdict(list)
    for i, m in enumerate(images):
        images_at[m.step].append(i)

    # (plan id) -> list of (message step, waypoint index, image number)
    by_plan: dict[int, list[tuple[int, int, int]]] = defaultdict(list)
    known = [*replan_at.values(), *(p for v in latents_at.values() for p, _ in v)]
    next_id = max(known, default=-1) + 1
    unpaired_steps = []
    for step in sorted(images_at):
        idx = images_at[step]
        lat = latents_at.get(step, [])
        if len(lat) == len(idx):
            for (plan, index), i in zip(lat, idx, strict=True):
                by_plan[plan].append((step, index, i))
            continue
        unpaired_steps.append(step)
        announced = replan_at.get(step)
        if announced is None:
            announced, next_id = next_id, next_id + 1
        for k, i in enumerate(idx):
            by_plan[announced].append((step, k, i))
    if unpaired_steps:
        out.warnings.append(
            f"plan images at {len(unpaired_steps)} step(s) (first {unpaired_steps[0]}) have no "
            "matching /plan/latent messages; waypoints taken in image order")

    # Where each image is shown: a plan logged at once (one step t) is spread over t, t+1, ...
    placed: dict[int, list[tuple[int, int, int]]] = {}
    start: dict[int, int] = {}
    for plan, rows in by_plan.items():
        start[plan] = min(s for s, _, _ in rows)
        at_once = all(s == start[plan] for s, _, _ in rows)
        placed[plan] = sorted((s + idx, idx, i) if at_once else (s, idx, i) for s, idx, i in rows)

    # One plan per start step: the adopted one (its replan event) or else the last in the file.
    by_start: dict[int, list[int]] = defaultdict(list)
    for plan in sorted(placed, key=lambda p: by_plan[p][0][2]):
        by_start[start[plan]].append(plan)
    chosen: list[int] = []
    for s in sorted(by_start):
        rivals = by_start[s]
        named = replan_at.get(s)
        keep = named if named is not None and named in rivals else rivals[-1]
        out.dropped += sum(len(placed[p]) for p in rivals if p != keep)
        if len(rivals) > 1:
            out.warnings.append(f"{len(rivals)} plans start at step {s}; showing plan {keep}")
        chosen.append(keep)

    steps: list[int] = []
    times: list[int] = []
    blobs: list[bytes] = []
    pids: list[int] = []
    wps: list[int] = []
    for k, plan in enumerate(chosen):
        until = start[chosen[k + 1]] if k + 1 < len(chosen) else None
        for step, waypoint, i in placed[plan]:
            if until is not None and step >= until:
                out.dropped += 1
                continue
            steps.append(step)
            times.append(images[i].log_time_ns)
            blobs.append(bytes(decode_image_msg(images[i].data).data))
            pids.append(plan)
            wps.append(waypoint)
    order = np.argsort(np.asarray(steps, dtype=np.int64), kind="stable")
    out.steps = np.asarray(steps, dtype=np.int64)[order]
    out.log_times_ns = np.asarray(times, dtype=np.int64)[order]
    out.blobs = [blobs[i] for i in order]
    out.plan_ids = np.asarray(pids, dtype=np.int64)[order]
    out.waypoints = np.asarray(wps, dtype=np.int64)[order]
    out.plans = chosen
    return out


@dataclass
class Scores:
    """Plan scores split into adopted and candidate plans, per score name."""

    adopted: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
    candidates: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]

    @property
    def count(self) -> int:
        """Number of score values."""
        return sum(len(v[0]) for d in (self.adopted, self.candidates) for v in d.values())


def plan_scores(reader: EpisodeReader, adopted_plans: set[int]) -> Scores:
    """(steps, log times, values) per score name, for adopted and candidate plans.

    When no plan is known to be adopted, every score counts as adopted.
    """
    rows = reader.plan_scores()
    times = [m.log_time_ns for m in reader.messages(TOPIC_PLAN_SCORE)]
    groups: dict[bool, dict[str, list[tuple[int, int, float]]]] = {True: defaultdict(list),
                                                                   False: defaultdict(list)}
    for (step, plan, name, value), t in zip(rows, times, strict=True):
        adopted = not adopted_plans or plan in adopted_plans
        groups[adopted][name].append((step, t, value))

    def arrays(d: dict[str, list[tuple[int, int, float]]]
               ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        out = {}
        for name, items in d.items():
            items.sort(key=lambda r: r[0])
            out[name] = (np.asarray([r[0] for r in items], dtype=np.int64),
                         np.asarray([r[1] for r in items], dtype=np.int64),
                         np.asarray([r[2] for r in items], dtype=np.float64))
        return out

    return Scores(arrays(groups[True]), arrays(groups[False]))
