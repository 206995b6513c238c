"""The episode writer: one episode → one crash-safe MCAP file.

    with EpisodeWriter(folder, facts, spec_text=spec) as ep:
        ep.image(step, obs)                    # /observation/image
        ep.action(step, action)                # /action
        ep.state(step, env.get_state())        # /state
    # → folder/<id>.mcap, complete; an exception inside leaves folder/<id>.mcap.partial
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from vpa.constants import (
    ATTACHMENT_SPEC,
    ATTACHMENT_SPEC_MEDIA,
    EPISODE_SUFFIX,
    IMAGE_TOPICS,
    MAX_STEP,
    META_EPISODE,
    META_STATUS,
    STATUS_COMPLETE,
    TOPIC_ACTION,
    TOPIC_EVENT,
    TOPIC_IMAGE,
    TOPIC_PLAN_LATENT,
    TOPIC_PLAN_SCORE,
    TOPIC_STATE,
)
from vpa.errors import LogWriteError
from vpa.log.container import McapFile
from vpa.log.metadata import EpisodeFacts, sha256_text
from vpa.log.schema import (
    ACTION_TYPE,
    EVENT_TYPE,
    IMAGE_TYPE,
    PLAN_LATENT_TYPE,
    PLAN_SCORE_TYPE,
    STATE_TYPE,
    encode_image_msg,
    encode_msg,
    encode_png,
    encode_vector_msg,
    schema_text,
)


def status_record(status: str, steps: int, messages: int) -> dict[str, str]:
    """The ``vpa.status`` metadata record."""
    return {"status": status, "steps": str(steps), "messages": str(messages),
            "finished_ns": str(time.time_ns())}


class EpisodeWriter:
    """Writes one episode; a context manager that refuses misuse and never overwrites.

    Args:
        folder: the dataset folder; the file is ``folder/<facts.episode_id>.mcap``.
        facts: the episode facts (written at once as the ``vpa.episode`` metadata record).
        spec_text: the recorder spec (TOML text), attached to the file when given.
        flush_every: close a chunk and flush to the OS every this many steps.
        compression: chunk compression (``none``, ``lz4``, ``zstd``).

    Raises:
        LogWriteError: the file exists already, the folder is missing, or a message is bad.
    """

    def __init__(self, folder: str | Path, facts: EpisodeFacts, *, spec_text: str | None = None,
                 flush_every: int = 8, compression: str = "lz4") -> None:
        if flush_every < 1:
            raise LogWriteError(f"flush_every must be >= 1, got {flush_every}")
        if spec_text is not None and facts.spec_sha256 and (
                sha256_text(spec_text) != facts.spec_sha256):
            raise LogWriteError(f"facts.spec_sha256 {facts.spec_sha256[:12]}... is not the "
                                f"sha256 of the spec text given ({sha256_text(spec_text)[:12]}"
                                "...); pass the text the facts describe")
        self.facts = facts
        self.path = Path(folder) / f"{facts.episode_id}{EPISODE_SUFFIX}"
        self._file: McapFile | None = None
        self._spec_text = spec_text
        self._flush_every = flush_every
        self._compression = compression
        self._last_flush_step = 0
        self._max_step = -1
        self._messages = 0
        self._finished = False
        self._channels: dict[str, int] = {}
        self._n_actions = len(facts.action_names)
        self._n_states = len(facts.state_names)

    # --- lifecycle ---------------------------------------------------------------------------
    def open(self) -> EpisodeWriter:
        """Create the ``.partial`` and write the facts and the spec."""
        if self._file is not None:
            raise LogWriteError(f"{self.path}: writer already opened")
        record = self.facts.to_record()  # may refuse the facts: before any file exists
        self._file = McapFile(self.path, compression=self._compression)
        self._file.metadata(META_EPISODE, record)
        if self._spec_text is not None:
            self._file.attachment(ATTACHMENT_SPEC, ATTACHMENT_SPEC_MEDIA,
                                  self._spec_text.encode(), self.facts.created_ns)
        self._file.flush()
        return self

    def __enter__(self) -> EpisodeWriter:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.finish()
        else:
            self.abort()

    def finish(self) -> Path:
        """Write the status record, finish, fsync and publish ``<id>.mcap``."""
        f = self._require_open()
        f.metadata(META_STATUS, status_record(STATUS_COMPLETE, self.steps, self._messages))
        self._finished = True
        return f.close()

    def abort(self) -> Path:
        """Stop; the flushed part stays as ``<id>.mcap.partial`` for ``vpa recover``."""
        self._finished = True
        if self._file is None:
            return self.path
        return self._file.abort()

    @property
    def steps(self) -> int:
        """Number of steps written so far (highest step + 1)."""
        return self._max_step + 1

    # --- messages ----------------------------------------------------------------------------
    def image(self, step: int, image: np.ndarray, topic: str = TOPIC_IMAGE,
              log_time_ns: int | None = None) -> None:
        """Log a uint8 image (H, W, C) as PNG on an image topic."""
        if topic not in IMAGE_TOPICS:
            raise LogWriteError(f"{topic!r} is not an image topic; use one of {IMAGE_TOPICS}")
        t = time.time_ns() if log_time_ns is None else log_time_ns
        self.encoded_image(step, encode_png(image), topic, t)

    def encoded_image(self, step: int, data: bytes, topic: str = TOPIC_IMAGE,
                      log_time_ns: int | None = None, fmt: str = "png") -> None:
        """Log already-encoded PNG/JPEG bytes on an image topic (no re-encoding)."""
        t = time.time_ns() if log_time_ns is None else log_time_ns
        self._write(topic, IMAGE_TYPE, step, encode_image_msg(data, t, fmt), t)

    def action(self, step: int, values: Sequence[float] | np.ndarray,
               log_time_ns: int | None = None) -> None:
        """Log the action applied at ``step`` (it leads from frame ``step`` to ``step + 1``)."""
        _check_step(step)
        data = self._vector(values, self._n_actions, "action", self.facts.action_names)
        self._write(TOPIC_ACTION, ACTION_TYPE, step, encode_vector_msg(step, data),
                    log_time_ns)

    def state(self, step: int, values: Sequence[float] | np.ndarray,
              log_time_ns: int | None = None) -> None:
        """Log the ground-truth state at ``step``."""
        _check_step(step)
        data = self._vector(values, self._n_states, "state", self.facts.state_names)
        self._write(TOPIC_STATE, STATE_TYPE, step, encode_vector_msg(step, data),
                    log_time_ns)

    def event(self, step: int, kind: str, detail: dict[str, Any] | None = None,
              log_time_ns: int | None = None) -> None:
        """Log an event (``reset``, ``replan``, ``success``, ...) with JSON detail."""
        text = json.dumps(detail or {}, sort_keys=True, allow_nan=False, default=_json_default)
        self._write(TOPIC_EVENT, EVENT_TYPE, step,
                    encode_msg(EVENT_TYPE, step=step, kind=kind, detail=text), log_time_ns)

    def plan_latent(self, step: int, plan: int, index: int, latent: np.ndarray,
                    log_time_ns: int | None = None) -> None:
        """Log one waypoint latent of plan ``plan`` (made at ``step``)."""
        data = np.asarray(latent, dtype=np.float32).ravel()
        if not np.all(np.isfinite(data)):
            raise LogWriteError(f"plan latent at step {step} has non-finite values: {data}")
        self._write(TOPIC_PLAN_LATENT, PLAN_LATENT_TYPE, step,
                    encode_msg(PLAN_LATENT_TYPE, step=step, plan=plan, index=index, data=data),
                    log_time_ns)

    def plan_score(self, step: int, plan: int, name: str, value: float,
                   log_time_ns: int | None = None) -> None:
        """Log a named score of plan ``plan``."""
        if not math.isfinite(value):
            raise LogWriteError(f"plan score {name!r} at step {step} is not finite: {value}")
        self._write(TOPIC_PLAN_SCORE, PLAN_SCORE_TYPE, step,
                    encode_msg(PLAN_SCORE_TYPE, step=step, plan=plan, name=name,
                               value=float(value)), log_time_ns)

    # --- plumbing ----------------------------------------------------------------------------
    def _vector(self, values: Sequence[float] | np.ndarray, n: int, what: str,
                names: tuple[str, ...]) -> np.ndarray:
        data = np.asarray(values, dtype=np.float64).ravel()
        if n and data.shape[0] != n:
            raise LogWriteError(f"{what} has {data.shape[0]} values, the episode declares {n} "
                                f"({', '.join(names)})")
        if not np.all(np.isfinite(data)):
            raise LogWriteError(f"{what} has non-finite values {data.tolist()}; "
                                "refusing to record NaN/inf")
        return data

    def _require_open(self) -> McapFile:
        if self._file is None:
            raise LogWriteError(f"{self.path}: writer not opened (use it as a context manager)")
        if self._finished:
            raise LogWriteError(f"{self.path}: writer already finished or aborted")
        return self._file

    def _write(self, topic: str, msgtype: str, step: int, data: bytes,
               log_time_ns: int | None) -> None:
        f = self._require_open()
        _check_step(step)
        t = time.time_ns() if log_time_ns is None else log_time_ns
        if not 0 <= t < 1 << 64:  # MCAP log times are uint64
            raise LogWriteError(f"log_time_ns must be in [0, 2**64), got {t}")
        cid = self._channels.get(topic)
        if cid is None:
            cid = f.channel(topic, msgtype, schema_text(msgtype))
            self._channels[topic] = cid
        f.message(cid, data, t, step)
        self._messages += 1
        if step > self._max_step:
            self._max_step = step
            if step - self._last_flush_step >= self._flush_every:
                f.flush()
                self._last_flush_step = step


def _check_step(step: int) -> None:
    if not 0 <= step <= MAX_STEP:  # what the index stores (int32), within MCAP's uint32
        raise LogWriteError(f"step must be in [0, {MAX_STEP}], got {step}")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")
