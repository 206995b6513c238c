"""The episode reader: typed access to one episode file.

    ep = EpisodeReader("datasets/bw/ab12.mcap")
    steps, frames = ep.frames()          # (N,), (N, 64, 64, C) uint8
    steps, actions = ep.actions()        # (M,), (M, A) float64
    ep.facts.stream, ep.status, ep.steps

Everything downstream of the recorder reads episodes through this class. A ``.partial`` is
refused unless ``allow_partial=True`` (readers never treat a partial as data).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vpa.constants import (
    ATTACHMENT_SPEC,
    META_EPISODE,
    META_STATUS,
    PARTIAL_SUFFIX,
    STATUS_INCOMPLETE,
    TOPIC_ACTION,
    TOPIC_CONTEXT,
    TOPIC_EVENT,
    TOPIC_IMAGE,
    TOPIC_PLAN_LATENT,
    TOPIC_PLAN_SCORE,
    TOPIC_STATE,
)
from vpa.errors import LogReadError
from vpa.log.checks import episode_problems
from vpa.log.metadata import EpisodeFacts
from vpa.log.scan import Scan, scan
from vpa.log.schema import decode_image_msg, decode_msg, decode_png


@dataclass(frozen=True)
class RawMessage:
    """One message as stored: topic, step (MCAP sequence), log time and CDR bytes."""

    topic: str
    step: int
    log_time_ns: int
    data: bytes


@dataclass(frozen=True)
class Event:
    """One ``/event`` message."""

    step: int
    kind: str
    detail: dict[str, Any]
    log_time_ns: int


class EpisodeReader:
    """Reads one episode (the whole file is scanned once, on open).

    Args:
        path: an episode ``.mcap`` file.
        allow_partial: accept a ``.partial`` or cut-short file, keeping what is readable.

    Raises:
        LogReadError: not an MCAP file, not a vpa episode, cut short, or a ``.partial``.
    """

    def __init__(self, path: str | Path, *, allow_partial: bool = False) -> None:
        self.path = Path(path)
        if self.path.name.endswith(PARTIAL_SUFFIX) and not allow_partial:
            raise LogReadError(f"{self.path}: a .partial is an unfinished recording, not data; "
                               f"run `vpa recover {self.path}`")
        self._scan: Scan = scan(self.path, allow_truncated=allow_partial)
        records = self._scan.metadata_named(META_EPISODE)
        if not records:
            raise LogReadError(f"{self.path}: no {META_EPISODE} metadata; not a vpa episode "
                               "(use `vpa info` for any MCAP, `vpa convert` to import it)")
        self.facts = EpisodeFacts.from_record(records[0], where=str(self.path))
        self.truncated = not self._scan.complete
        finished = not (allow_partial and (self.truncated or self.path.name.endswith(
            PARTIAL_SUFFIX) or not self._scan.metadata_named(META_STATUS)))
        problems = episode_problems(self.path, self._scan, self.facts, finished=finished)
        if problems:
            raise LogReadError(f"{self.path}: " + "; ".join(problems))
        status = self._scan.metadata_named(META_STATUS)
        self.status: str = status[-1].get("status", STATUS_INCOMPLETE) if status else (
            STATUS_INCOMPLETE)
        self._by_topic: dict[str, list[RawMessage]] = {}
        for m in self._scan.messages:
            topic = self._scan.topic_of(m.channel_id)
            self._by_topic.setdefault(topic, []).append(
                RawMessage(topic, m.sequence, m.log_time, m.data))

    # --- overview ----------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, int]:
        """Message count per topic."""
        return {t: len(v) for t, v in sorted(self._by_topic.items())}

    @property
    def steps(self) -> int:
        """Number of observation frames."""
        return len(self._by_topic.get(TOPIC_IMAGE, []))

    @property
    def size_bytes(self) -> int:
        """File size."""
        return self._scan.size_bytes

    @property
    def time_span_ns(self) -> tuple[int, int]:
        """(first, last) log time over all messages; (0, 0) when empty."""
        times = [m.log_time for m in self._scan.messages]
        return (min(times), max(times)) if times else (0, 0)

    @property
    def spec_text(self) -> str | None:
        """The recorder spec attached to the episode, if any."""
        for a in self._scan.attachments:
            if a.name == ATTACHMENT_SPEC:
                return bytes(a.data).decode()
        return None

    @property
    def metadata(self) -> dict[str, list[dict[str, str]]]:
        """Every metadata record by name."""
        out: dict[str, list[dict[str, str]]] = {}
        for m in self._scan.metadata:
            out.setdefault(m.name, []).append(dict(m.metadata))
        return out

    # --- messages ----------------------------------------------------------------------------
    def messages(self, topic: str, start: int | None = None,
                 stop: int | None = None) -> list[RawMessage]:
        """Raw messages of ``topic`` with ``start <= step < stop``, in file order."""
        msgs = self._by_topic.get(topic, [])
        if start is None and stop is None:
            return list(msgs)
        lo = -1 if start is None else start
        hi = np.iinfo(np.int64).max if stop is None else stop
        return [m for m in msgs if lo <= m.step < hi]

    def iter_images(self, topic: str = TOPIC_IMAGE, start: int | None = None,
                    stop: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
        """(step, uint8 image) of an image topic, decoded one at a time."""
        c = self.facts.image_shape[2]
        for m in self.messages(topic, start, stop):
            yield m.step, decode_png(decode_image_msg(m.data).data, c)

    def frames(self, topic: str = TOPIC_IMAGE, start: int | None = None,
               stop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Steps (N,) int64 and images (N, H, W, C) uint8 of an image topic."""
        msgs = self.messages(topic, start, stop)
        h, w, c = self.facts.image_shape
        out = np.empty((len(msgs), h, w, c), dtype=np.uint8)
        steps = np.empty(len(msgs), dtype=np.int64)
        for i, m in enumerate(msgs):
            img = decode_png(decode_image_msg(m.data).data, c)
            if img.shape != out.shape[1:]:
                raise LogReadError(f"{self.path}: {topic} step {m.step} has shape {img.shape}, "
                                   f"the episode declares {self.facts.image_shape}")
            out[i] = img
            steps[i] = m.step
        return steps, out

    def context(self) -> np.ndarray | None:
        """The first context (obstacles-only) image, or None."""
        for _, img in self.iter_images(TOPIC_CONTEXT):
            return img
        return None

    def _vectors(self, topic: str, start: int | None, stop: int | None,
                 width: int) -> tuple[np.ndarray, np.ndarray]:
        msgs = self.messages(topic, start, stop)
        store_type = "vpa_msgs/msg/Action" if topic == TOPIC_ACTION else "vpa_msgs/msg/State"
        steps = np.empty(len(msgs), dtype=np.int64)
        rows = []
        names = "action_names" if topic == TOPIC_ACTION else "state_names"
        for i, m in enumerate(msgs):
            msg = decode_msg(store_type, m.data)
            steps[i] = msg.step
            rows.append(np.asarray(msg.data, dtype=np.float64))
            if len(rows[-1]) != width:
                raise LogReadError(f"{self.path}: {topic} step {msg.step} has "
                                   f"{len(rows[-1])} values, {names} names {width} "
                                   f"({list(getattr(self.facts, names))}); the episode is "
                                   "malformed")
            if not np.all(np.isfinite(rows[-1])):
                raise LogReadError(f"{self.path}: {topic} step {msg.step} holds non-finite "
                                   f"values {rows[-1].tolist()}; the episode is malformed "
                                   "(the writer never records NaN or inf)")
        if not rows:
            return steps, np.zeros((0, width), dtype=np.float64)
        return steps, np.stack(rows)

    def actions(self, start: int | None = None,
                stop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Steps (M,) and actions (M, A); the action at step t leads from frame t to t + 1."""
        return self._vectors(TOPIC_ACTION, start, stop, len(self.facts.action_names))

    def states(self, start: int | None = None,
               stop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Steps (M,) and ground-truth states (M, S)."""
        return self._vectors(TOPIC_STATE, start, stop, len(self.facts.state_names))

    def events(self) -> list[Event]:
        """Every ``/event`` message."""
        out = []
        for m in self.messages(TOPIC_EVENT):
            msg = decode_msg("vpa_msgs/msg/Event", m.data)
            try:
                detail = json.loads(msg.detail) if msg.detail else {}
            except json.JSONDecodeError:
                detail = {"text": msg.detail}
            out.append(Event(msg.step, msg.kind, detail, m.log_time_ns))
        return out

    def plan_latents(self) -> list[tuple[int, int, int, np.ndarray]]:
        """(step, plan, index, latent) of every ``/plan/latent`` message."""
        out = []
        for m in self.messages(TOPIC_PLAN_LATENT):
            msg = decode_msg("vpa_msgs/msg/PlanLatent", m.data)
            out.append((msg.step, msg.plan, msg.index, np.asarray(msg.data, dtype=np.float32)))
        return out

    def plan_scores(self) -> list[tuple[int, int, str, float]]:
        """(step, plan, name, value) of every ``/plan/score`` message."""
        out = []
        for m in self.messages(TOPIC_PLAN_SCORE):
            msg = decode_msg("vpa_msgs/msg/PlanScore", m.data)
            out.append((msg.step, msg.plan, msg.name, float(msg.value)))
        return out
