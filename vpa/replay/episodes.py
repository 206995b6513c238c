"""One episode → its entity subtree ``/episodes/<stream>/<id>/`` (see :mod:`vpa.replay.layout`).

Every topic goes as columns on the ``step`` and ``log_time`` timelines: observation, context,
goal and plan images as encoded blobs (no decoding), the actions as arrows on the observation
and as one series per action column, the simulator state as one series per state column,
events as a text log, and for executions the plan beside the frames, distance to goal and plan
scores (:mod:`vpa.replay.execution`). Facts, status and warnings go in a static ``info``
document.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import rerun as rr

from vpa.constants import (
    STREAM_EXECUTION,
    TOPIC_ACTION,
    TOPIC_CONTEXT,
    TOPIC_GOAL_IMAGE,
    TOPIC_IMAGE,
    TOPIC_STATE,
    TOPIC_TRACKER_IMAGE,
)
from vpa.log.reader import EpisodeReader, Event
from vpa.log.schema import decode_image_msg
from vpa.replay import layout as L
from vpa.replay.execution import (
    EVENT_DISTANCE,
    EVENT_REPLAN,
    Outcome,
    PlanFrames,
    distances,
    outcome_of,
    plan_frames,
    plan_strip,
    replans,
    score_tables,
)
from vpa.replay.geometry import ActionFrame, make_arrows, pixel_map
from vpa.replay.send import ColumnSender

_ERROR_WORDS = ("fail", "error", "abort", "timeout", "collision")
# Series colours, one per method label (in order of first use), the same in every task.
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))


@dataclass(frozen=True)
class EpisodeSummary:
    """What one replayed episode put in the recording.

    Attributes:
        episode_id / stream / domain / status: from the episode.
        path: the episode file.
        root: its entity subtree.
        frames / context_frames / goal_frames / plan_frames / tracker_frames: images sent per
            topic (tracker: what the tracker was given, with ``reconstruct_observation``).
        plans: ids of the plans drawn (executions).
        replans: number of ``replan`` events.
        distances / scores: points of the distance and plan-score plots.
        state_series / action_series: names of the scalar series sent.
        events: lines in the text log.
        arrows: the action drawer used ('' when the actions are not drawn).
        coordinates: where the world → pixel map came from (``normalised`` when unknown).
        task: the task id (executions run by ``vpa eval``/``vpa act``; '' when unknown).
        label: what ran: the evaluated method (``vpa+graph+final``, ``vpa:hand k1``), else
            the act method; ``plan`` for a plan under review.
        last_step: the last observed step.
        outcome: ``success``, ``failure`` or ``unfinished`` (executions; '' otherwise).
        final_distance: distance to the goal at the end (None when not logged).
        reason: why the execution stopped (the ``done`` event's reason).
        entities: every entity path sent, sorted.
        warnings: what was odd about this episode (also printed on stderr).
    """

    episode_id: str
    stream: str
    domain: str
    status: str
    path: str
    root: str
    frames: int = 0
    context_frames: int = 0
    goal_frames: int = 0
    plan_frames: int = 0
    tracker_frames: int = 0
    plans: tuple[int, ...] = ()
    replans: int = 0
    distances: int = 0
    scores: int = 0
    state_series: tuple[str, ...] = ()
    action_series: tuple[str, ...] = ()
    events: int = 0
    arrows: str = ""
    coordinates: str = ""
    task: str = ""
    label: str = ""
    last_step: int = 0
    outcome: str = ""
    final_distance: float | None = None
    reason: str = ""
    entities: tuple[str, ...] = ()
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def is_execution(self) -> bool:
        """True for a plan/act run."""
        return self.stream == STREAM_EXECUTION

    @property
    def is_plan_review(self) -> bool:
        """An execution-stream episode without actions: a plan before anything moves."""
        return self.is_execution and not self.action_series and self.plan_frames > 0

    @property
    def short_task(self) -> str:
        """The task's number (``000`` of ``block-wall-000``), else the task id."""
        return short_task(self.task)

    @property
    def title(self) -> str:
        """``000 · vpa+graph+final`` for an execution of a task, else the episode id."""
        if self.task and self.label:
            return f"{self.short_task} · {self.label}"
        return self.episode_id

    def has(self, part: str) -> bool:
        """Whether the entity ``root/part`` (or something below it) was sent."""
        path = f"{self.root}/{part}"
        return any(e == path or e.startswith(path + "/") for e in self.entities)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        out = asdict(self)
        for k, v in out.items():
            if isinstance(v, tuple):
                out[k] = list(v)
        return out


def short_task(task_id: str) -> str:
    """``000`` of ``block-wall-000``: the trailing number of a task id (else the whole id)."""
    head, sep, tail = task_id.rpartition("-")
    return tail if sep and head and tail.isdigit() else task_id


def execution_label(facts: Any) -> str:
    """What ran: the evaluated method (with its hand-selection candidate), else the method."""
    extra = facts.extra if isinstance(facts.extra, dict) else {}
    if facts.source == "plan":
        return "plan"
    ev = extra.get("evaluation")
    if isinstance(ev, dict) and isinstance(ev.get("method"), str) and ev["method"]:
        k = ev.get("candidate")
        ok = isinstance(k, int) and not isinstance(k, bool) and k >= 0
        return ev["method"] + (f" k{k}" if ok else "")
    method = extra.get("method") or facts.spec_name
    return str(method) if method else ""


def execution_task(facts: Any) -> str:
    """The task id of an execution ('' when it has none)."""
    task = facts.extra.get("task") if isinstance(facts.extra, dict) else None
    if isinstance(task, dict) and isinstance(task.get("task_id"), str):
        return str(task["task_id"])
    return ""


def _images(sender: ColumnSender, reader: EpisodeReader, topic: str, entity: str) -> int:
    msgs = reader.messages(topic)
    if not msgs:
        return 0
    steps = np.fromiter((m.step for m in msgs), dtype=np.int64, count=len(msgs))
    times = np.fromiter((m.log_time_ns for m in msgs), dtype=np.int64, count=len(msgs))
    blobs = [bytes(decode_image_msg(m.data).data) for m in msgs]
    sender.images(entity, steps, times, blobs)
    return len(msgs)


def _names(declared: tuple[str, ...], width: int, prefix: str) -> tuple[str, ...]:
    if len(declared) == width:
        return declared
    return tuple(f"{prefix}{i}" for i in range(width))


def _level(kind: str) -> str:
    if kind == EVENT_REPLAN:
        return "WARN"
    if any(w in kind.lower() for w in _ERROR_WORDS):
        return "ERROR"
    return "INFO"


def _event_text(e: Event) -> str:
    detail = json.dumps(e.detail, sort_keys=True) if e.detail else ""
    if e.kind == EVENT_REPLAN and isinstance(e.detail.get("plan"), int):
        return f"replan → plan {e.detail['plan']}" + (f"  {detail}" if len(e.detail) > 1 else "")
    return f"{e.kind}  {detail}".rstrip()


def _info_markdown(reader: EpisodeReader, summary: dict[str, Any], warnings: list[str]) -> str:
    f = reader.facts
    rows = [("id", f.episode_id), ("stream", f.stream), ("domain", f.domain),
            ("source", f.source), ("status", reader.status), ("file", str(reader.path)),
            ("steps", str(reader.steps)), ("seed", str(f.seed)), ("spec", f.spec_name),
            ("vpa version", f.vpa_version),
            ("actions", ", ".join(f.action_names) or "—"),
            ("state", ", ".join(f.state_names) or "—"),
            ("action arrows", summary["arrows"] or "not drawn"),
            ("coordinates", summary["coordinates"])]
    lines = [f"# {f.stream} episode `{f.episode_id}`", "", "| | |", "|---|---|"]
    lines += [f"| {k} | {str(v).replace('|', '/')} |" for k, v in rows]
    lines += ["", "## Topics", ""]
    lines += [f"- `{t}`: {n}" for t, n in reader.topics.items()]
    if f.env_params:
        lines += ["", "## Environment", "", "```json",
                  json.dumps(f.env_params, indent=2, sort_keys=True, default=str), "```"]
    if warnings:
        lines += ["", "## Warnings", ""] + [f"- {w}" for w in warnings]
    return "\n".join(lines) + "\n"


class _Episode:
    """Sends the parts of one episode and notes what was sent (the summary's fields)."""

    def __init__(self, rec: rr.RecordingStream, reader: EpisodeReader, warnings: list[str]):
        self.reader = reader
        self.root = L.episode_root(reader.facts.stream, reader.facts.episode_id)
        self.sender = ColumnSender(rec)
        self.entities: list[str] = []
        self.warnings = warnings
        self.fields: dict[str, Any] = {"arrows": "", "coordinates": "—"}

    def path(self, part: str, name: str | None = None) -> str:
        """The entity ``root/part[/name]``, noted as sent."""
        path = L.entity(self.root, part, name)
        self.entities.append(path)
        return path

    def images(self) -> None:
        for topic, part, key in ((TOPIC_IMAGE, L.OBS_IMAGE, "frames"),
                                 (TOPIC_CONTEXT, L.CONTEXT_IMAGE, "context_frames"),
                                 (TOPIC_GOAL_IMAGE, L.GOAL_IMAGE, "goal_frames"),
                                 (TOPIC_TRACKER_IMAGE, L.TRACKER_IMAGE, "tracker_frames")):
            n = _images(self.sender, self.reader, topic, L.entity(self.root, part))
            if n:
                self.path(part)
            self.fields[key] = n
        if self.fields["frames"] == 0:
            self.warnings.append("no observation images (/observation/image)")

    def series(self, topic: str, part: str, steps: np.ndarray, values: np.ndarray,
               declared: tuple[str, ...], key: str) -> tuple[str, ...]:
        times = np.asarray([m.log_time_ns for m in self.reader.messages(topic)], np.int64)
        names = _names(declared, values.shape[1], part[0])
        if not len(steps):
            self.fields[key] = ()
            return names
        for j, name in enumerate(names):
            self.sender.scalars(self.path(part, name), steps, times, values[:, j])
        self.fields[key] = names
        return names

    def arrows(self, ac_names: tuple[str, ...], ac_steps: np.ndarray, actions: np.ndarray,
               st_names: tuple[str, ...], st_steps: np.ndarray, states: np.ndarray) -> None:
        facts = self.reader.facts
        pmap, pmap_warning = pixel_map(facts.env_params, facts.image_shape)
        arrows = make_arrows(ActionFrame(ac_names, ac_steps, actions, st_names, st_steps,
                                         states, pmap))
        if arrows is None:
            self.warnings.append(
                f"actions {list(ac_names)} are not drawn: no drawer knows them (grasp_x_m.. "
                "drop_y_m, or dx_m/dy_m); they are plotted under action/")
            return
        times = np.asarray([m.log_time_ns for m in self.reader.messages(TOPIC_ACTION)],
                           np.int64)
        self.sender.arrows(self.path(L.OBS_ACTION), ac_steps, times, arrows.origins,
                           arrows.vectors, arrows.labels)
        self.fields["arrows"] = f"{arrows.kind} ({arrows.note})" if arrows.note else arrows.kind
        self.fields["coordinates"] = pmap.source
        self.warnings += [w for w in (pmap_warning, arrows.warning) if w]

    def events(self, events: list[Event]) -> None:
        shown = [e for e in events if e.kind != EVENT_DISTANCE]
        if shown:
            self.sender.text_log(
                self.path(L.EVENTS), np.asarray([e.step for e in shown], np.int64),
                np.asarray([e.log_time_ns for e in shown], np.int64),
                [_event_text(e) for e in shown], [_level(e.kind) for e in shown])
        self.fields["events"] = len(shown)

    def execution(self, events: list[Event], ac_steps: np.ndarray,
                  colour: tuple[int, int, int]) -> None:
        facts = self.reader.facts
        self.fields.update(task=execution_task(facts), label=execution_label(facts))
        name = self.fields["label"] or facts.episode_id
        rp = replans(events)
        d_steps, d_times, d_values, d_bad = distances(events)
        if len(d_steps):
            path = self.path(L.DISTANCE)
            self.sender.static(path, rr.SeriesLines(names=name, colors=[colour], widths=2.0))
            self.sender.scalars(path, d_steps, d_times, d_values)
        if d_bad:
            self.warnings.append(f"{d_bad} 'distance' event(s) lack a finite "
                                 "detail.distance; not plotted")
        pf = plan_frames(self.reader, events, ac_steps)
        self.warnings += pf.warnings
        if pf.blobs:
            self.sender.images(self.path(L.PLAN_IMAGE), pf.steps, pf.log_times_ns, pf.blobs)
            self.sender.scalars(self.path(L.PLAN_ID), pf.steps, pf.log_times_ns, pf.plan_ids)
            on_plan = pf.waypoints >= 0  # -1: the goal, tracked once the plan is passed
            path = self.path(L.PLAN_WAYPOINT)
            self.sender.static(path, rr.SeriesLines(names=name, colors=[colour], widths=2.0,
                                                    interpolation_mode="StepAfter"))
            self.sender.scalars(path, pf.steps[on_plan], pf.log_times_ns[on_plan],
                                pf.waypoints[on_plan])
            self.strips(pf)
        adopted = {p for _, p, _ in rp if p is not None} | set(pf.plan_list)
        tables = score_tables(self.reader, adopted)
        if tables:
            self.sender.documents(self.path(L.PLAN_SCORES),
                                  np.asarray([t.step for t in tables], np.int64),
                                  np.asarray([t.log_time_ns for t in tables], np.int64),
                                  [t.markdown for t in tables])
        frames = self.reader.messages(TOPIC_IMAGE)
        last_step = max((m.step for m in frames), default=0)
        last_time = max((m.log_time_ns for m in frames), default=0)
        outcome = outcome_of(events, last_step, last_time, (d_steps, d_times, d_values),
                             review=len(ac_steps) == 0)
        self.outcome(outcome, name, colour)
        self.status(outcome, pf, (d_steps, d_values), frames)
        self.fields.update(replans=len(rp), distances=len(d_steps), plan_frames=len(pf.blobs),
                           plans=tuple(pf.plan_list), scores=sum(t.values for t in tables),
                           outcome=outcome.kind, final_distance=outcome.final_distance,
                           reason=outcome.reason, last_step=max(last_step, outcome.step,
                                                                int(pf.steps.max(initial=0))))
        if not (pf.blobs or len(d_steps) or rp):
            self.warnings.append("execution episode without plan images, replan or distance "
                                 "events; see the convention in vpa.replay")

    def strips(self, pf: PlanFrames) -> None:
        """Each plan's waypoints in a strip from its start step; the tracked one boxed."""
        s_steps, s_times, s_blobs, boxes = [], [], [], {}
        for plan in pf.plans:
            blob, plan_boxes = plan_strip(plan)
            if blob:
                s_steps.append(plan.start)
                s_times.append(plan.waypoints[0][2])
                s_blobs.append(blob)
                boxes[plan.plan_id] = plan_boxes
        if not s_blobs:
            return
        self.sender.images(self.path(L.PLAN_STRIP), np.asarray(s_steps, np.int64),
                           np.asarray(s_times, np.int64), s_blobs)
        rows = [(k, boxes[int(p)][int(w)]) for k, (p, w) in enumerate(zip(pf.plan_ids,
                                                                          pf.waypoints,
                                                                          strict=True))
                if int(p) in boxes and int(w) in boxes[int(p)]]
        if rows:
            pick = np.asarray([k for k, _ in rows], np.int64)
            xywh = np.asarray([b for _, b in rows], np.float64)
            self.sender.boxes(self.path(L.PLAN_STRIP_TRACKED), pf.steps[pick],
                              pf.log_times_ns[pick], xywh[:, :2] + xywh[:, 2:] / 2,
                              xywh[:, 2:] / 2 + 1.0,
                              [f"waypoint {int(w)}" for w in pf.waypoints[pick]])

    def outcome(self, outcome: Outcome, name: str, colour: tuple[int, int, int]) -> None:
        """The end: a log line and the final distance, at the last step."""
        step = np.asarray([outcome.step], np.int64)
        when = np.asarray([outcome.log_time_ns], np.int64)
        self.sender.text_log(self.path(L.OUTCOME), step, when, [f"{name}: {outcome.text}"],
                             ["INFO" if outcome.kind == "success" else "WARN"])
        if outcome.final_distance is not None:
            path = self.path(L.FINAL_DISTANCE)
            self.sender.static(path, rr.SeriesPoints(names=f"{name} (end)", colors=[colour],
                                                     markers="circle", marker_sizes=6.0))
            self.sender.scalars(path, step, when, np.asarray([outcome.final_distance]))

    def status(self, outcome: Outcome, pf: PlanFrames, dist: tuple[np.ndarray, np.ndarray],
               frames: list[Any]) -> None:
        """One line per observed step: what is tracked, the distance; at the end the outcome."""
        if not frames:
            return
        tracked = {int(s): int(w) for s, w in zip(pf.steps, pf.waypoints, strict=True)}
        last_wp = {p.plan_id: p.last_index for p in pf.plans}
        plan_at = {int(s): int(p) for s, p in zip(pf.steps, pf.plan_ids, strict=True)}
        distance_at = {int(s): float(v) for s, v in zip(*dist, strict=True)}
        review = self.fields.get("action_series") == () and bool(pf.blobs)
        steps, times, texts = [], [], []
        for m in frames:
            s = int(m.step)
            if s >= outcome.step and outcome.kind in ("success", "failure"):
                line = outcome.text
            elif s in tracked and tracked[s] >= 0:
                of = last_wp.get(plan_at[s], tracked[s])
                verb = "waypoint" if review else "tracking waypoint"
                line = f"step {s} · {verb} {tracked[s]} of {of} (plan {plan_at[s]})"
            elif s in tracked:
                line = f"step {s} · plan passed: acting toward the goal image"
            elif pf.blobs:
                line = f"step {s} · no plan in force"
            else:
                line = f"step {s} · acting toward the goal image (no plan)"
            if s in distance_at and line != outcome.text:
                line += f" · distance {distance_at[s]:.3f}"
            steps.append(s)
            times.append(m.log_time_ns)
            texts.append(line)
        if review:  # the plan's own steps (waypoint i at step i) go past the start frame
            for s, w, t in zip(pf.steps, pf.waypoints, pf.log_times_ns, strict=True):
                if int(s) > steps[-1]:
                    steps.append(int(s))
                    times.append(int(t))
                    texts.append(f"step {int(s)} · waypoint {int(w)} of "
                                 f"{last_wp.get(plan_at[int(s)], int(w))}")
        if steps[-1] < outcome.step:
            steps.append(outcome.step)
            times.append(outcome.log_time_ns)
            texts.append(outcome.text)
        self.sender.documents(self.path(L.STATUS), np.asarray(steps, np.int64),
                              np.asarray(times, np.int64), texts)

    def summary(self) -> EpisodeSummary:
        r, f = self.reader, self.reader.facts
        self.sender.static(self.path(L.INFO), rr.TextDocument(
            _info_markdown(r, self.fields, self.warnings), media_type=rr.MediaType.MARKDOWN))
        return EpisodeSummary(episode_id=f.episode_id, stream=f.stream, domain=f.domain,
                              status=r.status, path=str(r.path), root=self.root,
                              entities=tuple(sorted(set(self.entities))),
                              warnings=tuple(self.warnings), **self.fields)


def log_episode(rec: rr.RecordingStream, reader: EpisodeReader,
                warnings: list[str] | None = None,
                colours: dict[str, tuple[int, int, int]] | None = None) -> EpisodeSummary:
    """Send one episode to ``rec`` under ``/episodes/<stream>/<id>``.

    Args:
        rec: the recording stream (its sinks already set).
        reader: the open episode.
        warnings: warnings found before opening (a ``.partial`` replayed, ...); kept in the
            episode's info document and summary.
        colours: series colour per execution label, shared by the episodes of one replay so
            that a method has the same colour in every task (new labels are added).

    Returns:
        What was sent.

    Raises:
        ReplayError: Rerun refused a column.
        LogReadError: a message of the episode does not decode.
    """
    # Decode first, so that a corrupt message stops the episode before anything is sent.
    st_steps, states = reader.states()
    ac_steps, actions = reader.actions()
    events = reader.events()
    ep = _Episode(rec, reader, list(warnings or []))
    ep.images()
    st_names = ep.series(TOPIC_STATE, L.STATE, st_steps, states, reader.facts.state_names,
                         "state_series")
    ac_names = ep.series(TOPIC_ACTION, L.ACTION, ac_steps, actions, reader.facts.action_names,
                         "action_series")
    if len(ac_steps):
        ep.arrows(ac_names, ac_steps, actions, st_names, st_steps, states)
    ep.events(events)
    if reader.facts.stream == STREAM_EXECUTION:
        colours = {} if colours is None else colours
        label = execution_label(reader.facts)
        if label not in colours:
            colours[label] = PALETTE[len(colours) % len(PALETTE)]
        ep.execution(events, ac_steps, colours[label])
    frames = reader.messages(TOPIC_IMAGE)
    ep.fields["last_step"] = max([m.step for m in frames] + [ep.fields.get("last_step", 0)])
    return ep.summary()
