"""ROS bags → episodes: ROS1 ``.bag``, ROS2 bags (sqlite3 or mcap storage; a bag directory or a
single ``.db3``/``.mcap`` file), all read through ``rosbags.highlevel.AnyReader``.

    spec = ConvertSpec.from_file("recorders/rope-pr2.toml")
    report = convert_rosbag(["pokes.bag"], spec, "datasets/rope")

One bag at a time, messages in bag-time order: every ``stride``-th image of the image topic is
decoded, checked to have the bag's one size, preprocessed and becomes a frame; actions and
states are matched to frames by bag time, past-only, within ``[sync] max_age_s`` (see
:class:`~vpa.ingest.convert_spec.SyncSpec`); a message on the reset topic, a time gap or a
frame count ends an episode. Each episode's sync report (frames, matched, dropped, max skew)
is kept in ``facts.extra['sync']``. Log times of the episode's messages are the bag times.

Bad input is reported as one :class:`~vpa.errors.ConvertError` line: a missing topic (listing
the bag's topics), a message type that is not an image / has no numbers / has no definition, a
truncated or corrupt bag, images that change size. The episode in progress is then dropped;
episodes completed before it are whole and stay (a rerun skips them).
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.highlevel.anyreader import AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from vpa.constants import STREAM_LABELLED
from vpa.data.fields import NumericFields
from vpa.errors import ConvertError, SpecError
from vpa.ingest.convert import (
    ConvertReport,
    EpisodeBuffer,
    EpisodeResult,
    episode_id,
    prepare_out,
    publish,
)
from vpa.ingest.convert_spec import ConvertSpec
from vpa.ingest.ros_images import (
    COMPRESSED_IMAGE_TYPE,
    IMAGE_TYPES,
    RAW_IMAGE_TYPE,
    decode_image,
    decode_raw,
)
from vpa.log.metadata import EpisodeFacts


def _sqlite_errors() -> tuple[type[BaseException], ...]:
    """The errors of the sqlite3 storage (rosbags reads it through apsw)."""
    import sqlite3

    try:
        import apsw
    except ImportError:  # pragma: no cover - apsw is a rosbags dependency
        return (sqlite3.Error,)
    return (sqlite3.Error, apsw.Error)


_READ_ERRORS: tuple[type[BaseException], ...] = (
    AnyReaderError, Reader1Error, Reader2Error, SerdeError, *_sqlite_errors(), struct.error,
    EOFError, OSError, ValueError, KeyError, IndexError, UnicodeDecodeError, RuntimeError)
_OPEN_ERRORS: tuple[type[BaseException], ...] = (*_READ_ERRORS, FileNotFoundError)

Progress = Callable[[int], None]


def convert_rosbag(bags: Sequence[str | Path], spec: ConvertSpec, out: str | Path, *,
                   progress: Progress | None = None, workers: int = 1) -> ConvertReport:
    """Convert bags into episodes in ``out``.

    Args:
        bags: ROS1 ``.bag`` files, ROS2 bag folders, or single ``.db3``/``.mcap`` files.
        spec: the conversion spec (``[topics] image`` is required).
        out: the dataset folder (created if missing).
        progress: called with the number of messages read since the last call.
        workers: threads that decode and preprocess images while the bag is read (0: do it
            in the reading thread). The result does not depend on it.

    Returns:
        What was written and what was there already.

    Raises:
        SpecError: the spec maps no image topic.
        ConvertError: bad input (see the module docstring).
    """
    if not spec.topics.image:
        raise SpecError("no image topic: set [topics] image in the spec or pass --image-topic")
    folder = prepare_out(out)
    report = ConvertReport(out=str(folder))
    for bag in bags:
        _BagConversion(Path(bag), spec, folder, report, progress, max(0, workers)).run()
    return report


def bag_topics(bag: str | Path) -> dict[str, tuple[str, int]]:
    """Topic → (message type, message count) of a bag.

    Raises:
        ConvertError: the bag does not open.
    """
    with _open(Path(bag)) as reader:
        return {name: (info.msgtype or "?", info.msgcount)
                for name, info in sorted(reader.topics.items())}


@lru_cache(maxsize=2)
def _typestore(ros1: bool) -> Typestore:
    """The fallback types for bags without definitions (building one takes ~0.1 s)."""
    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)


@contextmanager
def _open(path: Path) -> Iterator[AnyReader]:
    """An open AnyReader on one bag; every way it fails to open is a ConvertError."""
    if not path.exists():
        raise ConvertError(f"{path}: no such bag file or folder")
    store = _typestore(path.suffix == ".bag")
    try:
        reader = AnyReader([path], default_typestore=store)
        reader.open()
    except _OPEN_ERRORS as exc:
        text = str(exc)
        if "Message type" in text or "definition" in text or "typ" in type(exc).__name__:
            raise ConvertError(f"{path}: the bag's message definitions do not load "
                               f"({type(exc).__name__}: {exc}); re-record it with complete "
                               "definitions") from exc
        raise ConvertError(f"{path}: cannot open the bag: it is truncated or corrupt, or not a "
                           f"ROS bag ({type(exc).__name__}: {exc})") from exc
    try:
        yield reader
    finally:
        reader.close()


@dataclass
class _Latest:
    """The latest message of a matched topic."""

    time_ns: int = -1
    values: np.ndarray | None = None
    serial: int = -1


@dataclass
class _SyncStats:
    frames: int = 0
    matched: int = 0
    dropped: int = 0
    max_skew_ns: int = 0
    received: int = 0
    used: set[int] = field(default_factory=set)
    reused: int = 0

    def report(self, max_age_ns: int, lookup: str) -> dict[str, Any]:
        return {"frames": self.frames, "matched": self.matched, "dropped": self.dropped,
                "max_skew_ns": self.max_skew_ns, "max_age_ns": max_age_ns, "lookup": lookup,
                "actions_received": self.received,
                "actions_unused": max(0, self.received - len(self.used)),
                "actions_reused": self.reused}


class _BagConversion:
    """One bag → episodes (the state of one pass over the bag)."""

    def __init__(self, path: Path, spec: ConvertSpec, out: Path, report: ConvertReport,
                 progress: Progress | None, workers: int) -> None:
        self.path, self.spec, self.out, self.report = path, spec, out, report
        self.progress = progress
        self.workers = workers
        self.pool: ThreadPoolExecutor | None = None
        # frames submitted for decoding + preprocessing, not yet in the buffer, in order:
        # (bag time, image index, future of (raw shape, frame))
        self.pending: deque[tuple[int, int, Future[tuple[tuple[int, ...], np.ndarray]]]] = (
            deque())
        self.last_time = 0
        self.spec_text = spec.to_toml()
        self.spec_sha = spec.sha256
        self.max_age_ns = round(spec.sync.max_age_s * 1e9)
        self.gap_ns = round(spec.episodes.gap_s * 1e9)
        t = spec.topics
        self.actions = NumericFields(t.action, t.action_fields) if t.action else None
        self.states = NumericFields(t.state, t.state_fields) if t.state else None
        self.latest_action = _Latest()
        self.latest_state = _Latest()
        self.latest_context: tuple[int, np.ndarray] | None = None
        self.buf: EpisodeBuffer | None = None
        self.sync = _SyncStats()
        self.index = 0
        self.images_seen = 0
        self.raw_shape: tuple[int, ...] | None = None
        self.reset_pending = False
        self.first_written = len(report.episodes)

    # --- the pass ------------------------------------------------------------------------------
    def run(self) -> None:
        self.report.sources.append(str(self.path))
        with _open(self.path) as reader:
            self.reader = reader
            self.ros1 = not reader.is2
            conns = self._connections(reader)
            if self.workers > 0:
                self.pool = ThreadPoolExecutor(self.workers, thread_name_prefix="vpa-convert")
            try:
                for conn, t, raw in self._messages(reader, conns):
                    self._on_message(conn.topic, conn.msgtype, t, raw)
                self._end_episode()
            except BaseException:
                self._drop_episode()
                raise
            finally:
                if self.pool is not None:
                    self.pool.shutdown(wait=True, cancel_futures=True)

    def _messages(self, reader: AnyReader, conns: list[Any]) -> Iterator[tuple[Any, int, Any]]:
        it = reader.messages(connections=conns)
        n = 0
        while True:
            try:
                item = next(it)
            except StopIteration:
                break
            except _READ_ERRORS as exc:
                raise ConvertError(self._where_broken(n, exc)) from exc
            n += 1
            self.report.messages += 1
            if self.progress is not None and n % 256 == 0:
                self.progress(256)
            yield item
        if self.progress is not None:
            self.progress(n % 256)

    def _where_broken(self, n: int, exc: BaseException) -> str:
        kept = len(self.report.episodes) - self.first_written
        return (f"{self.path}: the bag is truncated or corrupt after {n} messages "
                f"({type(exc).__name__}: {exc}); {kept} complete episode(s) of it were kept, "
                "the one in progress was dropped")

    def _connections(self, reader: AnyReader) -> list[Any]:
        topics = reader.topics
        t, e = self.spec.topics, self.spec.episodes
        wanted = {t.image: "[topics] image (--image-topic)", t.action: "[topics] action",
                  t.state: "[topics] state", t.context: "[topics] context",
                  e.reset_topic: "[episodes] reset_topic"}
        wanted.pop("", None)
        listing = ", ".join(f"{name} ({info.msgtype})" for name, info in sorted(topics.items()))
        for topic, key in wanted.items():
            if topic not in topics:
                raise ConvertError(f"{self.path}: no topic {topic!r} ({key}); the bag's topics "
                                   f"are: {listing or 'none'}")
        for topic in (t.image, t.context):
            if topic and topics[topic].msgtype not in IMAGE_TYPES:
                raise ConvertError(f"{self.path}: {topic} has type {topics[topic].msgtype}; an "
                                   f"image topic must be one of {', '.join(IMAGE_TYPES)}")
        for topic in (t.image, t.action, t.state, t.context):
            msgtype = topics[topic].msgtype if topic else None
            if topic and msgtype not in reader.typestore.types:
                raise ConvertError(f"{self.path}: {topic} has message type {msgtype!r}, which "
                                   "the bag has no definition for and vpa does not know; "
                                   "record the bag with message definitions")
        return [c for c in reader.connections if c.topic in wanted]

    def _deserialize(self, raw: Any, msgtype: str, topic: str, t: int) -> Any:
        try:
            return self.reader.deserialize(raw, msgtype)
        except _READ_ERRORS as exc:
            raise ConvertError(f"{self.path}: a {msgtype} message on {topic} at {t} ns does not "
                               f"deserialise ({type(exc).__name__}: {exc}); the bag is "
                               "corrupt") from exc

    def _on_message(self, topic: str, msgtype: str, t: int, raw: Any) -> None:
        spec = self.spec
        if topic == spec.topics.image:
            self._on_image(msgtype, t, raw)
        elif topic == spec.topics.action and self.actions is not None:
            values = self.actions(self._deserialize(raw, msgtype, topic, t))
            self.latest_action = _Latest(t, values, self.latest_action.serial + 1)
            if self.buf is not None:
                self.sync.received += 1
        elif topic == spec.topics.state and self.states is not None:
            values = self.states(self._deserialize(raw, msgtype, topic, t))
            self.latest_state = _Latest(t, values, self.latest_state.serial + 1)
        elif topic == spec.topics.context:
            img = self._image(msgtype, t, raw, topic)
            self.latest_context = (t, self._preprocess(img, topic, t))
        if topic == spec.episodes.reset_topic:
            self.reset_pending = True
            self.latest_action = _Latest(serial=self.latest_action.serial)
            self.latest_state = _Latest(serial=self.latest_state.serial)

    # --- frames --------------------------------------------------------------------------------
    def _image(self, msgtype: str, t: int, raw: Any, topic: str) -> np.ndarray:
        try:
            return self._decode(msgtype, raw, topic, t)
        except ConvertError as exc:
            raise ConvertError(f"{self.path}: {topic} at {t} ns: {exc}") from exc

    def _check_size(self, shape: tuple[int, ...], index: int, t: int) -> None:
        if self.raw_shape is None:
            self.raw_shape = shape
        elif shape != self.raw_shape:
            raise ConvertError(
                f"{self.path}: {self.spec.topics.image} image {index} at {t} ns is "
                f"{shape[1]}x{shape[0]}x{shape[2]}, earlier images are "
                f"{self.raw_shape[1]}x{self.raw_shape[0]}x{self.raw_shape[2]}; a bag's "
                "images must all have one size (split the bag, or convert each part)")

    def _decode(self, msgtype: str, raw: Any, topic: str, t: int) -> np.ndarray:
        if msgtype == RAW_IMAGE_TYPE:
            fields = _parse_raw_image(memoryview(raw), self.ros1)
            if fields is not None:  # the fast path: no copy of the pixels
                return decode_raw(*fields)
        elif msgtype != COMPRESSED_IMAGE_TYPE:
            raise ConvertError(f"{msgtype} is not an image type")
        return decode_image(msgtype, self._deserialize(raw, msgtype, topic, t))

    def _preprocess(self, img: np.ndarray, topic: str, t: int) -> np.ndarray:
        try:
            return self.spec.preprocess(img)
        except ConvertError as exc:
            raise ConvertError(f"{self.path}: {topic} at {t} ns: {exc}") from exc

    def _frame(self, msgtype: str, t: int, raw: Any) -> tuple[tuple[int, ...], np.ndarray]:
        """Decode and preprocess one image (runs in a worker thread)."""
        img = self._image(msgtype, t, raw, self.spec.topics.image)
        return img.shape, self._preprocess(img, self.spec.topics.image, t)

    def _submit(self, msgtype: str, t: int, raw: Any, index: int) -> None:
        if self.pool is not None:
            fut = self.pool.submit(self._frame, msgtype, t, raw)
        else:
            fut = Future()
            try:
                fut.set_result(self._frame(msgtype, t, raw))
            except Exception as exc:  # delivered in order by _drain, like a worker's
                fut.set_exception(exc)
        self.pending.append((t, index, fut))
        self._drain(2 * self.workers + 2)

    def _drain(self, keep: int) -> None:
        """Move finished frames into the buffer, in order, until ``keep`` are pending."""
        while len(self.pending) > keep:
            t, index, fut = self.pending.popleft()
            shape, frame = fut.result()
            self._check_size(shape, index, t)
            assert self.buf is not None  # frames are pending only inside an episode
            self.buf.add_frame(t, frame)

    def _on_image(self, msgtype: str, t: int, raw: Any) -> None:
        self.images_seen += 1
        if (self.images_seen - 1) % self.spec.episodes.stride:
            return
        e = self.spec.episodes
        steps = len(self.buf) + len(self.pending) if self.buf is not None else 0
        if self.buf is not None and (self.reset_pending
                                     or (self.gap_ns and t - self.last_time > self.gap_ns)
                                     or (e.max_frames and steps >= e.max_frames)):
            self._end_episode()
            steps = 0
        self.reset_pending = False
        if self.buf is None:
            self.buf = EpisodeBuffer()
            self.sync = _SyncStats()
            if self.latest_context is not None:
                self.buf.context = self.latest_context
        buf = self.buf
        step = steps
        self.last_time = t
        self._submit(msgtype, t, raw, self.images_seen - 1)
        self.sync.frames += 1
        if self.actions is not None:
            target = step - 1 if self.spec.sync.lookup == "next_frame" else step
            if target >= 0:
                self._match_action(buf, target, t)
        if self.states is not None:
            la = self.latest_state
            if la.values is not None and 0 <= t - la.time_ns <= self.max_age_ns:
                buf.states[step] = (la.time_ns, la.values)

    def _match_action(self, buf: EpisodeBuffer, step: int, t: int) -> None:
        la = self.latest_action
        if la.values is None or t - la.time_ns > self.max_age_ns or la.time_ns > t:
            self.sync.dropped += 1
            return
        buf.actions[step] = (la.time_ns, la.values)
        self.sync.matched += 1
        self.sync.max_skew_ns = max(self.sync.max_skew_ns, t - la.time_ns)
        if la.serial in self.sync.used:
            self.sync.reused += 1
        self.sync.used.add(la.serial)

    # --- episodes ------------------------------------------------------------------------------
    def _drop_episode(self) -> None:
        for _, _, fut in self.pending:
            fut.cancel()
        self.pending.clear()
        if self.buf is not None:
            self.buf.close()
            self.buf = None

    def _end_episode(self) -> None:
        if self.buf is None:
            return
        self._drain(0)
        buf, self.buf = self.buf, None
        try:
            if len(buf) < self.spec.episodes.min_frames:
                self.report.too_short += 1
                return
            self._publish(buf)
        finally:
            buf.close()

    def _publish(self, buf: EpisodeBuffer) -> None:
        spec = self.spec
        eid = episode_id("rosbag", self.spec_sha, self.index, buf.digest())
        sync = self.sync.report(self.max_age_ns, spec.sync.lookup)
        if spec.stream != STREAM_LABELLED:
            sync = {"frames": self.sync.frames}
        assert buf.shape is not None  # a buffer has at least one frame
        facts = EpisodeFacts(
            episode_id=eid, stream=spec.stream, domain=spec.domain,
            source=f"rosbag:{self.path.name}", spec_name=spec.name, spec_sha256=self.spec_sha,
            action_names=self.actions.names if self.actions is not None else (),
            state_names=self.states.names if self.states is not None else (),
            image_shape=buf.shape, created_ns=buf.times_ns[0],
            extra={"sync": sync, "bag": str(self.path), "episode_index": self.index,
                   "image_topic": spec.topics.image, "action_topic": spec.topics.action,
                   "bag_time_ns": [buf.times_ns[0], buf.times_ns[-1]],
                   "has_context": buf.context is not None})
        status = publish(self.out, facts, buf, self.spec_text)
        self.report.episodes.append(EpisodeResult(eid, len(buf), status, sync))
        self.report.frames += len(buf)
        self.index += 1


# --- sensor_msgs/Image without a copy of the pixels --------------------------------------------

def _parse_raw_image(view: memoryview, ros1: bool
                     ) -> tuple[int, int, str, int, int, memoryview] | None:
    """(height, width, encoding, step, is_bigendian, data) of a serialised
    ``sensor_msgs/Image``, or None when the bytes are not the plain layout (then the caller
    deserialises with rosbags)."""
    try:
        if ros1:
            (flen,) = struct.unpack_from("<I", view, 12)  # seq, stamp.sec, stamp.nsec
            pos = 16 + flen
            height, width, elen = struct.unpack_from("<III", view, pos)
            pos += 12
            encoding = bytes(view[pos : pos + elen]).decode()
            pos += elen
            bigendian, step, dlen = struct.unpack_from("<BII", view, pos)
            pos += 9
        else:
            if bytes(view[:2]) != b"\x00\x01":  # big-endian CDR: let rosbags do it
                return None
            (flen,) = struct.unpack_from("<I", view, 12)  # after header, sec, nanosec
            pos = 16 + flen
            pos += -(pos - 4) % 4
            height, width, elen = struct.unpack_from("<III", view, pos)
            pos += 12
            encoding = bytes(view[pos : pos + elen - 1]).decode()
            pos += elen
            (bigendian,) = struct.unpack_from("<B", view, pos)
            pos += 1
            pos += -(pos - 4) % 4
            step, dlen = struct.unpack_from("<II", view, pos)
            pos += 8
        data = view[pos : pos + dlen]
        if len(data) != dlen:
            return None
    except (struct.error, UnicodeDecodeError):
        return None
    return height, width, encoding, step, bigendian, data
