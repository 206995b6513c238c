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
- ``/plan/score`` messages carry the score(s) of each plan considered at step ``t``; replay
  shows them as one table per planning step (``plan/scores``: a row per candidate, a column
  per score, the adopted plan, named by the ``replan`` event or drawn, marked).
- Distance to the goal: an ``/event`` of kind ``distance`` with detail
  ``{"distance": <float>}`` every step (plotted as ``distance``, not printed in the log).
- The goal image on ``/goal/image`` (usually once, at step 0).

Where the plan is shown (:func:`place_plans`):

- an execution (it has actions): at every step, the waypoint *being tracked*, i.e. the one the
  action of that step heads for. A plan adopted at step ``t`` with ``steps_per_waypoint`` k
  (the ``replan`` event's detail, 1 when absent) tracks waypoint ``1 + (s - t) // k`` at step
  ``s``; once its last waypoint is passed the loop acts toward the goal image (the final
  approach), which is then shown, until the next plan or the end. So plan and execution stay
  aligned however long the execution runs.
- a plan under review (no actions: ``vpa plan --out plan.mcap``): waypoint ``i`` at step
  ``t + i``, so stepping through time walks through the plan.

A plan is shown until the next adopted plan starts: waypoints of a superseded plan at or after
the step of its successor are not drawn (they are still in the episode file).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import cv2
import numpy as np

from vpa.constants import TOPIC_GOAL_IMAGE, TOPIC_IMAGE, TOPIC_PLAN_IMAGE, TOPIC_PLAN_SCORE
from vpa.log.reader import EpisodeReader, Event
from vpa.log.schema import decode_image_msg

EVENT_REPLAN = "replan"
EVENT_DISTANCE = "distance"


@dataclass
class Plan:
    """One adopted plan as logged.

    Attributes:
        plan_id: its id.
        start: the step it was made at.
        waypoints: (waypoint index, step logged, log time, encoded image), by index.
        at_once: every waypoint was logged at ``start`` (the convention), not one per step.
        steps_per_waypoint: from its ``replan`` event (1 when absent).
    """

    plan_id: int
    start: int
    waypoints: list[tuple[int, int, int, bytes]]
    at_once: bool
    steps_per_waypoint: int = 1

    @property
    def last_index(self) -> int:
        """Index of its last waypoint (the imagined goal)."""
        return max(i for i, _, _, _ in self.waypoints)


@dataclass
class PlanFrames:
    """The plan images of an execution as they will be shown.

    Attributes:
        steps: the step each image is shown at (N,), sorted.
        log_times_ns: log time of each image's message (N,).
        blobs: the encoded images (N).
        plan_ids / waypoints: the plan and waypoint index of each image (N,); waypoint -1 is
            the goal image (tracked once the plan is passed).
        plans: the adopted plans, by start step.
        dropped: images not drawn (superseded waypoints, duplicate plans).
        warnings: what did not follow the convention.
    """

    steps: np.ndarray
    log_times_ns: np.ndarray
    blobs: list[bytes]
    plan_ids: np.ndarray
    waypoints: np.ndarray
    plans: list[Plan] = field(default_factory=list)
    dropped: int = 0
    warnings: list[str] = field(default_factory=list)

    @property
    def plan_list(self) -> list[int]:
        """Ids of the plans drawn, by start step."""
        return [p.plan_id for p in self.plans]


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


def _steps_per_waypoint(events: list[Event]) -> dict[int, int]:
    out = {}
    for e in events:
        k = e.detail.get("steps_per_waypoint") if e.kind == EVENT_REPLAN else None
        if isinstance(k, int) and not isinstance(k, bool) and k >= 1:
            out[e.step] = k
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


def adopted_plans(reader: EpisodeReader, events: list[Event]) -> tuple[list[Plan], int,
                                                                       list[str]]:
    """The adopted plans of an execution (one per start step), images not drawn, warnings."""
    images = reader.messages(TOPIC_PLAN_IMAGE)
    warnings: list[str] = []
    if not images:
        return [], 0, warnings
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
        warnings.append(
            f"plan images at {len(unpaired_steps)} step(s) (first {unpaired_steps[0]}) have no "
            "matching /plan/latent messages; waypoints taken in image order")

    # One plan per start step: the adopted one (its replan event) or else the last in the file.
    start = {plan: min(s for s, _, _ in rows) for plan, rows in by_plan.items()}
    by_start: dict[int, list[int]] = defaultdict(list)
    for plan in sorted(by_plan, key=lambda p: by_plan[p][0][2]):
        by_start[start[plan]].append(plan)
    spw = _steps_per_waypoint(events)
    dropped = 0
    chosen: list[Plan] = []
    for s in sorted(by_start):
        rivals = by_start[s]
        named = replan_at.get(s)
        keep = named if named is not None and named in rivals else rivals[-1]
        dropped += sum(len(by_plan[p]) for p in rivals if p != keep)
        if len(rivals) > 1:
            warnings.append(f"{len(rivals)} plans start at step {s}; showing plan {keep}")
        rows = sorted(by_plan[keep], key=lambda r: (r[1], r[0]))
        chosen.append(Plan(keep, s, [(idx, step, images[i].log_time_ns,
                                      bytes(decode_image_msg(images[i].data).data))
                                     for step, idx, i in rows],
                           at_once=all(step == s for step, _, _ in rows),
                           steps_per_waypoint=spw.get(s, 1)))
    return chosen, dropped, warnings


def place_plans(plans: list[Plan], action_steps: np.ndarray, step_times: dict[int, int],
                goal: tuple[int, bytes] | None) -> tuple[list[tuple[int, int, int, int, bytes]],
                                                         int]:
    """Where each plan image is shown (see the module docstring).

    Args:
        plans: the adopted plans, by start step.
        action_steps: the steps with an action; empty for a plan under review.
        step_times: log time of each observed step (for the re-shown images).
        goal: (step, encoded image) of the goal, shown once a plan is passed; None if unknown.

    Returns:
        (step, log time, plan id, waypoint index or -1 for the goal, image) rows sorted by
        step, and how many logged waypoints are not shown.
    """
    rows: list[tuple[int, int, int, int, bytes]] = []
    starts = [p.start for p in plans]
    shown: set[tuple[int, int]] = set()
    if len(action_steps) == 0 or not all(p.at_once for p in plans):
        # A plan under review (or one logged a waypoint per step): each image at its step.
        for k, p in enumerate(plans):
            until = starts[k + 1] if k + 1 < len(plans) else None
            for idx, step, t_ns, blob in p.waypoints:
                at = p.start + idx if p.at_once else step
                if until is None or at < until:
                    rows.append((at, t_ns, p.plan_id, idx, blob))
                    shown.add((p.plan_id, idx))
    else:
        for s in (int(v) for v in np.unique(action_steps)):
            k = int(np.searchsorted(starts, s, side="right")) - 1
            if k < 0:
                continue  # acting before the first plan
            p = plans[k]
            idx = 1 + (s - p.start) // p.steps_per_waypoint
            t_ns = step_times.get(s, p.waypoints[0][2])
            if idx <= p.last_index:
                # the waypoint, or the last one logged before it when the indices have gaps
                i, blob = max(((i, b) for i, _, _, b in p.waypoints if i <= idx),
                              key=lambda r: r[0], default=(p.waypoints[0][0], p.waypoints[0][3]))
                rows.append((s, t_ns, p.plan_id, i, blob))
                shown.add((p.plan_id, i))
            elif goal is not None:
                rows.append((s, t_ns, p.plan_id, -1, goal[1]))
    rows.sort(key=lambda r: r[0])
    dropped = sum(len(p.waypoints) for p in plans) - len(shown)
    return rows, dropped if len(action_steps) == 0 else 0


def plan_frames(reader: EpisodeReader, events: list[Event],
                action_steps: np.ndarray | None = None) -> PlanFrames:
    """Place the ``/plan/image`` frames of an execution on the step timeline."""
    plans, dropped, warnings = adopted_plans(reader, events)
    steps = np.asarray([] if action_steps is None else action_steps, dtype=np.int64)
    step_times = {m.step: m.log_time_ns for m in reader.messages(TOPIC_IMAGE)}
    goals = reader.messages(TOPIC_GOAL_IMAGE)
    goal = (goals[-1].step, bytes(decode_image_msg(goals[-1].data).data)) if goals else None
    rows, not_shown = place_plans(plans, steps, step_times, goal)
    return PlanFrames(
        steps=np.asarray([r[0] for r in rows], dtype=np.int64),
        log_times_ns=np.asarray([r[1] for r in rows], dtype=np.int64),
        blobs=[r[4] for r in rows],
        plan_ids=np.asarray([r[2] for r in rows], dtype=np.int64),
        waypoints=np.asarray([r[3] for r in rows], dtype=np.int64),
        plans=plans, dropped=dropped + not_shown, warnings=warnings)


@dataclass(frozen=True)
class ScoreTable:
    """The candidates' scores of one planning step, as markdown.

    Attributes:
        step / log_time_ns: when the plans were made.
        markdown: a row per candidate (plan id), a column per score name, the chosen marked.
        values: how many score values it holds.
    """

    step: int
    log_time_ns: int
    markdown: str
    values: int


def _cell(value: float) -> str:
    return f"{value:.4g}" if np.isfinite(value) else str(value)


def score_tables(reader: EpisodeReader, adopted: set[int]) -> list[ScoreTable]:
    """One table per step with ``/plan/score`` messages; the adopted plan's row marked."""
    rows = reader.plan_scores()
    times = [m.log_time_ns for m in reader.messages(TOPIC_PLAN_SCORE)]
    at: dict[int, dict[int, dict[str, float]]] = defaultdict(lambda: defaultdict(dict))
    first_time: dict[int, int] = {}
    for (step, plan, name, value), t in zip(rows, times, strict=True):
        at[step][plan][name] = value
        first_time.setdefault(step, t)
    tables = []
    for step in sorted(at):
        plans = at[step]
        names = list(dict.fromkeys(n for scores in plans.values() for n in scores))
        chosen = [p for p in plans if p in adopted]
        lines = [f"**{len(plans)} candidate plan(s) at step {step}**"
                 + (f": plan {chosen[0]} chosen (▶)" if chosen else ""), "",
                 "| plan | " + " | ".join(names) + " |",
                 "|---|" + "---:|" * len(names)]
        for plan in sorted(plans):
            mark = f"▶ **{plan}**" if plan in adopted else str(plan)
            cells = [_cell(plans[plan][n]) if n in plans[plan] else "–" for n in names]
            if plan in adopted:
                cells = [f"**{c}**" for c in cells]
            lines.append(f"| {mark} | " + " | ".join(cells) + " |")
        tables.append(ScoreTable(step, first_time[step], "\n".join(lines) + "\n",
                                 sum(len(v) for v in plans.values())))
    return tables


EVENT_DONE = "done"
EVENT_FINAL_APPROACH = "final_approach"
REASONS = {"success": "reached the goal", "goal": "the plan ran out",
           "budget": "step budget spent", "no_plan": "no plan could be made"}


@dataclass(frozen=True)
class Outcome:
    """How an execution ended.

    Attributes:
        step / log_time_ns: the last step (the ``done`` event's, else the last observed).
        kind: ``success``, ``failure``, ``unfinished`` (no ``done`` event) or ``review``
            (a plan file: no actions, no ``done`` event).
        final_distance: the distance to the goal at the end (None when never logged).
        reason: the ``done`` event's reason ('' when unfinished).
    """

    step: int
    log_time_ns: int
    kind: str
    final_distance: float | None
    reason: str

    @property
    def text(self) -> str:
        """One line: ``✔ success at step 22 · final distance 0.497 (reached the goal)``."""
        mark = {"success": "✔ success", "failure": "✘ goal not reached",
                "review": "plan under review: nothing executed"}.get(
            self.kind, "… unfinished (no done event)")
        dist = f" · final distance {self.final_distance:.3f}" if self.final_distance is not None \
            else ""
        why = f" ({REASONS.get(self.reason, self.reason)})" if self.reason else ""
        return f"{mark} at step {self.step}{dist}{why}"


def outcome_of(events: list[Event], last_step: int, last_time_ns: int,
               distance: tuple[np.ndarray, np.ndarray, np.ndarray],
               review: bool = False) -> Outcome:
    """The outcome from the ``done`` event, else from the last step and distance.

    ``review``: the episode has no actions (a plan file): without a ``done`` event its outcome
    is ``review`` (nothing was executed), not ``unfinished``.
    """
    d_steps, _, d_values = distance
    last_d = float(d_values[-1]) if len(d_values) else None
    done = next((e for e in reversed(events) if e.kind == EVENT_DONE), None)
    if done is None:
        step = max(last_step, int(d_steps[-1]) if len(d_steps) else 0)
        return Outcome(step, last_time_ns, "review" if review else "unfinished", last_d, "")
    final = done.detail.get("final_distance")
    if not (isinstance(final, int | float) and not isinstance(final, bool)
            and np.isfinite(final)):
        final = last_d
    return Outcome(done.step, done.log_time_ns,
                   "success" if done.detail.get("success") is True else "failure",
                   None if final is None else float(final),
                   str(done.detail.get("reason", "")))


STRIP_COLUMNS = 9  # waypoints per row of a plan strip
STRIP_GAP_PX = 2


def plan_strip(plan: Plan) -> tuple[bytes, dict[int, tuple[float, float, float, float]]]:
    """Every waypoint of ``plan`` tiled in rows (PNG), and each one's box (x, y, w, h) in it."""
    frames: list[tuple[int, np.ndarray]] = []
    for i, _, _, b in plan.waypoints:
        f = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_UNCHANGED)
        if f is not None:
            frames.append((i, f))
    if not frames:
        return b"", {}
    h, w = frames[0][1].shape[:2]
    chans = 1 if frames[0][1].ndim == 2 else frames[0][1].shape[2]
    cols = min(len(frames), STRIP_COLUMNS)
    rows = -(-len(frames) // cols)
    g = STRIP_GAP_PX
    sheet = np.full((rows * (h + g) + g, cols * (w + g) + g) + ((chans,) if chans > 1 else ()),
                    96, np.uint8)
    boxes = {}
    for k, (i, f) in enumerate(frames):
        if f.shape[:2] != (h, w) or (f.ndim == 2) != (chans == 1):
            continue  # a waypoint of another size: left out of the strip
        y, x = g + (k // cols) * (h + g), g + (k % cols) * (w + g)
        sheet[y:y + h, x:x + w] = f
        boxes[i] = (float(x), float(y), float(w), float(h))
    ok, png = cv2.imencode(".png", sheet)
    return (bytes(png) if ok else b""), boxes
