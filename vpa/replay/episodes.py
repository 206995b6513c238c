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
    distances,
    plan_frames,
    plan_scores,
    replans,
)
from vpa.replay.geometry import ActionFrame, make_arrows, pixel_map
from vpa.replay.send import ColumnSender

_ERROR_WORDS = ("fail", "error", "abort", "timeout", "collision")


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
    entities: tuple[str, ...] = ()
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def is_execution(self) -> bool:
        """True for a plan/act run."""
        return self.stream == STREAM_EXECUTION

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

    def execution(self, events: list[Event]) -> None:
        rp = replans(events)
        d_steps, d_times, d_values, d_bad = distances(events)
        if len(d_steps):
            self.sender.scalars(self.path(L.DISTANCE), d_steps, d_times, d_values)
        if d_bad:
            self.warnings.append(f"{d_bad} 'distance' event(s) lack a finite "
                                 "detail.distance; not plotted")
        pf = plan_frames(self.reader, events)
        self.warnings += pf.warnings
        if pf.blobs:
            self.sender.images(self.path(L.PLAN_IMAGE), pf.steps, pf.log_times_ns, pf.blobs)
            self.sender.scalars(self.path(L.PLAN_TRACK, "plan"), pf.steps, pf.log_times_ns,
                                pf.plan_ids)
            self.sender.scalars(self.path(L.PLAN_TRACK, "waypoint"), pf.steps,
                                pf.log_times_ns, pf.waypoints)
        adopted = {p for _, p, _ in rp if p is not None} | set(pf.plans)
        scores = plan_scores(self.reader, adopted)
        for part, group in ((L.PLAN_SCORE, scores.adopted),
                            (L.PLAN_CANDIDATES, scores.candidates)):
            for name, (steps, times, values) in sorted(group.items()):
                path = self.path(part, name)
                if part == L.PLAN_CANDIDATES:
                    self.sender.static(path, rr.SeriesPoints(marker_sizes=3.0))
                self.sender.scalars(path, steps, times, values)
        self.fields.update(replans=len(rp), distances=len(d_steps), plan_frames=len(pf.blobs),
                           plans=tuple(pf.plans), scores=scores.count)
        if self.reader.facts.stream == STREAM_EXECUTION and not (pf.blobs or len(d_steps)
                                                                 or rp):
            self.warnings.append("execution episode without plan images, replan or distance "
                                 "events; see the convention in vpa.replay")

    def summary(self) -> EpisodeSummary:
        r, f = self.reader, self.reader.facts
        self.sender.static(self.path(L.INFO), rr.TextDocument(
            _info_markdown(r, self.fields, self.warnings), media_type=rr.MediaType.MARKDOWN))
        return EpisodeSummary(episode_id=f.episode_id, stream=f.stream, domain=f.domain,
                              status=r.status, path=str(r.path), root=self.root,
                              entities=tuple(sorted(set(self.entities))),
                              warnings=tuple(self.warnings), **self.fields)


def log_episode(rec: rr.RecordingStream, reader: EpisodeReader,
                warnings: list[str] | None = None) -> EpisodeSummary:
    """Send one episode to ``rec`` under ``/episodes/<stream>/<id>``.

    Args:
        rec: the recording stream (its sinks already set).
        reader: the open episode.
        warnings: warnings found before opening (a ``.partial`` replayed, ...); kept in the
            episode's info document and summary.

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
    ep.execution(events)
    return ep.summary()
