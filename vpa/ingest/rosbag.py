"""ROS bags → episodes: ROS1 ``.bag``, ROS2 bags (sqlite3 or mcap storage; a bag directory or a
single ``.db3``/``.mcap`` file), read through ``rosbags.highlevel.AnyReader``; MCAP files with
protobuf or JSON channels (Foxglove's image schemas) through
:class:`~vpa.ingest.mcap_source.McapSource`. A folder that is not a bag is the bags in it.
Type names are compared in their canonical spelling (:mod:`vpa.ingest.msgtypes`), so
``sensor_msgs/Image`` of a ROS 1 or Dashing bag is ``sensor_msgs/msg/Image``.

    spec = ConvertSpec.from_file("recorders/rope-pr2.toml")
    report = convert_rosbag(["pokes.bag"], spec, "datasets/rope")

One bag at a time, messages in bag-time order: every ``stride``-th image of the image topic is
decoded, checked to have the bag's one size, preprocessed and becomes a frame; actions and
states are matched to frames by bag time, past-only, within ``[sync] max_age_s`` (see
:class:`~vpa.ingest.convert_spec.SyncSpec`); a message on the reset topic, a time gap or a
frame count ends an episode (none of them: the whole bag is one). With ``action_mode`` delta
(the default for ``Pose``/``PoseStamped``) the action at step t is the change of the pose from
frame t to frame t+1. Each episode's sync report (frames, matched, dropped, max skew) is kept
in ``facts.extra['sync']``. Log times of the episode's messages are the bag times.

A labelled episode always has its actions: one to which no action message syncs is refused
(the error carries its sync report), and so is a conversion whose every episode is shorter
than ``[episodes] min_frames``.

Bad input is reported as one :class:`~vpa.errors.ConvertError` line: a missing topic (listing
the bag's topics), a message type that is not an image / has no numbers / has no definition, a
truncated or corrupt bag, images that change size. The episode in progress is then dropped;
episodes completed before it are whole and stay (a rerun skips them).
"""

from __future__ import annotations

import dataclasses
import os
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
from mcap.exceptions import McapError
from rosbags.highlevel import AnyReader
from rosbags.highlevel.anyreader import AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from vpa.constants import STREAM_LABELLED
from vpa.data.fields import NumericFields, delta, has_numbers
from vpa.errors import ConvertError, SpecError
from vpa.ingest.convert import (
    ConvertReport,
    EpisodeBuffer,
    EpisodeResult,
    encode_png_fast,
    episode_id,
    prepare_out,
    publish,
)
from vpa.ingest.convert_spec import ConvertSpec
from vpa.ingest.mapped import MappedBagError, mcap_file, mcap_messages, ros1_messages
from vpa.ingest.mcap_source import McapSource, is_foreign_mcap
from vpa.ingest.msgtypes import (
    ACTION_TYPES,
    COMPRESSED_IMAGE_TYPES,
    IMAGE_TYPES,
    POSE_TYPES,
    RAW_IMAGE,
    canonical,
)
from vpa.ingest.preprocess import Preprocess
from vpa.ingest.ros_images import decode_image, decode_jpeg_reduced, decode_raw, jpeg_header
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
    AnyReaderError, Reader1Error, Reader2Error, SerdeError, McapError, MappedBagError,
    *_sqlite_errors(),
    struct.error,
    EOFError, OSError, ValueError, KeyError, IndexError, UnicodeDecodeError, RuntimeError)
_OPEN_ERRORS: tuple[type[BaseException], ...] = (*_READ_ERRORS, FileNotFoundError)

Progress = Callable[[int], None]
_Frame = tuple[tuple[int, ...], np.ndarray, bytes]  # (decoded shape, preprocessed, PNG)


def convert_rosbag(bags: Sequence[str | Path], spec: ConvertSpec, out: str | Path, *,
                   progress: Progress | None = None, workers: int = 1) -> ConvertReport:
    """Convert bags into episodes in ``out``.

    Args:
        bags: ROS1 ``.bag`` files, ROS2 bag folders, or single ``.db3``/``.mcap`` files.
        spec: the conversion spec (without ``[topics] image``: the first bag's one image
            topic).
        out: the dataset folder (created if missing).
        progress: called with the number of messages read since the last call.
        workers: threads that decode and preprocess images while the bag is read (0: do it
            in the reading thread). The result does not depend on it.

    Returns:
        What was written and what was there already.

    Raises:
        ConvertError: bad input (see the module docstring), no image topic given and not
            exactly one in the first bag.
    """
    paths = expand_bags(bags)
    if not spec.topics.image:
        spec = dataclasses.replace(spec, topics=dataclasses.replace(
            spec.topics, image=_only_image_topic(paths)))
    folder = prepare_out(out)
    report = ConvertReport(out=str(folder), min_frames=spec.episodes.min_frames)
    for bag in paths:
        _BagConversion(bag, spec, folder, report, progress, max(0, workers)).run()
    if not report.episodes and report.too_short:
        lengths = ", ".join(str(n) for n in report.too_short_frames[:10])
        where = str(paths[0]) if len(paths) == 1 else f"{len(paths)} bags"
        what = (f"its one episode has {lengths} frame(s)" if report.too_short == 1 else
                f"its {report.too_short} episodes have {lengths} frames")
        raise ConvertError(f"{where}: nothing converted: {what}, fewer than the minimum of "
                           f"{spec.episodes.min_frames} for an episode ([episodes] min_frames, "
                           "--min-frames)")
    return report


def _only_image_topic(paths: Sequence[Path]) -> str:
    """The image topic of the first bag when it has exactly one.

    Raises:
        SpecError: no bag given.
        ConvertError: it has no image topic, or several.
    """
    if not paths:
        raise SpecError("no bag to convert")
    with _open(paths[0]) as reader:
        topics = sorted(reader.topics.items())
    images = [name for name, info in topics if canonical(info.msgtype or "") in IMAGE_TYPES]
    if len(images) == 1:
        return images[0]
    listing = ", ".join(f"{name} ({info.msgtype})" for name, info in topics) or "none"
    if not images:
        raise ConvertError(f"{paths[0]}: no image topic (types {', '.join(IMAGE_TYPES)}); "
                           f"the bag's topics are: {listing}")
    raise ConvertError(f"{paths[0]}: {len(images)} image topics ({', '.join(images)}); pick one "
                       "with --image-topic ([topics] image)")


_BAG_SUFFIXES = (".bag", ".db3", ".mcap")
MAX_WORKERS = 4  # a cap, so that a conversion leaves cores to the rest of the machine


def default_workers(cores: int | None = None) -> int:
    """Worker threads for a conversion: one per core, at most :data:`MAX_WORKERS`
    (``cores``: the cores this process may use). The reading thread mostly waits for the
    decoded frames, so it needs no core of its own (docs/performance.md, Conversion)."""
    if cores is None:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
            os.cpu_count() or 1)
    return max(1, min(MAX_WORKERS, cores))


def expand_bags(bags: Sequence[str | Path]) -> list[Path]:
    """The bags to convert: each path as it is, except that a folder that is not a ROS 2 bag
    (no ``metadata.yaml``) stands for the bags in it (``.bag``/``.db3``/``.mcap`` files and
    ROS 2 bag folders), sorted by name.

    Raises:
        ConvertError: a path does not exist, or a folder holds no bag.
    """
    out: list[Path] = []
    for bag in bags:
        p = Path(bag)
        if not p.exists():
            raise ConvertError(f"{p}: no such bag file or folder")
        if not p.is_dir() or (p / "metadata.yaml").exists():
            out.append(p)
            continue
        inner = sorted(q for q in p.iterdir()
                       if (q.is_file() and q.suffix in _BAG_SUFFIXES)
                       or (q.is_dir() and (q / "metadata.yaml").exists()))
        if not inner:
            names = ", ".join(sorted(q.name for q in p.iterdir())[:10]) or "nothing"
            raise ConvertError(f"{p}: not a bag (no metadata.yaml) and no bag in it (.bag, "
                               f".db3, .mcap files or ROS 2 bag folders); it holds {names}")
        out += inner
    return out


@dataclass(frozen=True)
class TopicListing:
    """One topic of a bag, for ``--list-topics``.

    Attributes:
        topic / msgtype / count: the topic, its type as the bag spells it, its messages.
        role: ``image`` (can be ``[topics] image``), ``action`` (a type robots command in),
            ``numbers`` (other numeric messages: an action or state with ``action_fields``),
            or empty.
        detail: for an image topic, its first image (``640x480 bgr8``) or why it does not
            decode.
    """

    topic: str
    msgtype: str
    count: int
    role: str
    detail: str = ""


def list_topics(bag: str | Path) -> list[TopicListing]:
    """Every topic of a bag and what it can serve as (images decode their first message).

    Raises:
        ConvertError: the bag does not open.
    """
    path = Path(bag)
    out = []
    with _open(path) as reader:
        fielddefs = getattr(reader.typestore, "fielddefs", {})
        for name, info in sorted(reader.topics.items()):
            msgtype = info.msgtype or "?"
            kind = canonical(msgtype)
            detail = ""
            if kind in IMAGE_TYPES:
                role = "image"
                detail = _first_image(path, reader, name, msgtype) if info.msgcount else ""
            elif kind in ACTION_TYPES:
                role = "action"
            elif has_numbers(fielddefs, kind) or has_numbers(fielddefs, msgtype):
                role = "numbers"
            else:
                role = ""
            if role in ("action", "numbers") and info.msgcount:
                detail = _first_fields(path, reader, name, msgtype)
            out.append(TopicListing(name, msgtype, info.msgcount, role, detail))
    return out


def _first_image(path: Path, reader: Any, topic: str, msgtype: str) -> str:
    """``640x480 bgr8`` of a topic's first image, or why it does not decode."""
    conns = [c for c in reader.connections if c.topic == topic]
    try:
        for _, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, _typestore_name(reader, msgtype))
            img = decode_image(msgtype, msg)
            how = getattr(msg, "encoding", "") or getattr(msg, "format", "")
            return f"{img.shape[1]}x{img.shape[0]} {how}".strip()
    except ConvertError as exc:
        return f"does not decode: {exc}"
    except _READ_ERRORS as exc:
        return f"does not read: {type(exc).__name__}: {exc}"
    return ""


def _first_fields(path: Path, reader: Any, topic: str, msgtype: str) -> str:
    """The numeric fields of a topic's first message, as ``--action-fields`` names them (a few,
    then how many), or why it does not read."""
    conns = [c for c in reader.connections if c.topic == topic]
    try:
        for _, _, raw in reader.messages(connections=conns):
            fields = NumericFields(topic)
            fields(reader.deserialize(raw, _typestore_name(reader, msgtype)))
            names = fields.names
            more = f", ... ({len(names)} in all)" if len(names) > 6 else ""
            return "fields " + ", ".join(names[:6]) + more
    except ConvertError as exc:
        return f"does not read: {exc}"
    except _READ_ERRORS as exc:
        return f"does not read: {type(exc).__name__}: {exc}"
    return ""


def _rosbag2_compressed(reader: Any) -> bool:
    """Whether rosbag2 compressed the bag's messages or files itself (rosbags' reader undoes
    that; a mapped read would not). True when it cannot tell."""
    try:
        return any(r.compression_mode for r in reader.readers)
    except AttributeError:
        return True


def _typestore_name(reader: Any, msgtype: str) -> str:
    """The name a reader's typestore knows ``msgtype`` by (its canonical spelling, for bags
    that spell it otherwise)."""
    types = reader.typestore.types
    if msgtype in types:
        return msgtype
    name = canonical(msgtype)
    return name if name in types else msgtype


@lru_cache(maxsize=2)
def _typestore(ros1: bool) -> Typestore:
    """The fallback types for bags without definitions (building one takes ~0.1 s)."""
    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)


@contextmanager
def _open(path: Path) -> Iterator[Any]:
    """An open reader (AnyReader, or McapSource for a protobuf/JSON MCAP file) on one bag;
    every way it fails to open is a ConvertError."""
    if not path.exists():
        raise ConvertError(f"{path}: no such bag file or folder")
    store = _typestore(path.suffix == ".bag")
    try:
        reader: Any = (McapSource(path) if is_foreign_mcap(path)
                       else AnyReader([path], default_typestore=store))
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
        self.pending: deque[tuple[int, int, Future[_Frame]]] = deque()
        self.last_time = 0
        self.spec_text = spec.to_toml()
        self.spec_sha = spec.sha256
        self.max_age_ns = round(spec.sync.max_age_s * 1e9)
        self.gap_ns = round(spec.episodes.gap_s * 1e9)
        t = spec.topics
        self.actions = NumericFields(t.action, t.action_fields) if t.action else None
        self.delta = False  # set from the action topic's type when the bag is open
        self.poses: dict[int, _Latest] = {}  # step → the latest pose at its frame (delta mode)
        self.states = NumericFields(t.state, t.state_fields) if t.state else None
        self.latest_action = _Latest()
        self.latest_state = _Latest()
        self.latest_context: tuple[int, np.ndarray] | None = None
        self.buf: EpisodeBuffer | None = None
        self.sync = _SyncStats()
        self.index = 0
        self.images_seen = 0
        self.raw_shape: tuple[int, ...] | None = None
        self.reduced: dict[tuple[int, int], tuple[int, Preprocess]] = {}
        self.reset_pending = False
        self.first_written = len(report.episodes)

    # --- the pass ------------------------------------------------------------------------------
    def run(self) -> None:
        self.report.sources.append(str(self.path))
        with _open(self.path) as reader:
            self.reader = reader
            self.ros1 = not reader.is2
            self.foreign = isinstance(reader, McapSource)
            conns = self._connections(reader)
            self.names = {c.msgtype: _typestore_name(reader, c.msgtype) for c in conns}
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
        fast = None  # views of a memory map where the bag allows (vpa/ingest/mapped.py)
        if not reader.is2:
            fast = ros1_messages(reader, conns)
        elif not self.foreign and not _rosbag2_compressed(reader):
            file = mcap_file(self.path)
            fast = mcap_messages(file, conns) if file is not None else None
        it = fast if fast is not None else reader.messages(connections=conns)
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
        images = [name for name, info in sorted(topics.items())
                  if canonical(info.msgtype or "") in IMAGE_TYPES]
        for topic, key in wanted.items():
            if topic not in topics:
                hint = (f"its image topics are {', '.join(images)}" if images
                        else "it has no image topic")
                raise ConvertError(f"{self.path}: no topic {topic!r} ({key}); {hint}; the "
                                   f"bag's topics are: {listing or 'none'}")
        for topic in (t.image, t.context):
            msgtype = topics[topic].msgtype or "?" if topic else ""
            if topic and canonical(msgtype) not in IMAGE_TYPES:
                hint = (f"its image topics are {', '.join(images)}" if images
                        else "the bag has no image topic")
                raise ConvertError(f"{self.path}: {topic} has type {msgtype}, not an image "
                                   f"type ({', '.join(IMAGE_TYPES)}); {hint}")
        for topic in (t.image, t.action, t.state, t.context):
            declared = topics[topic].msgtype if topic else None
            if topic and _typestore_name(reader, declared or "") not in reader.typestore.types:
                raise ConvertError(f"{self.path}: {topic} has message type {declared!r}, which "
                                   "the bag has no definition for and vpa does not know; "
                                   "record the bag with message definitions")
        if t.action:
            kind = canonical(topics[t.action].msgtype or "")
            mode = t.action_mode
            self.delta = mode == "delta" or (mode == "auto" and kind in POSE_TYPES)
        return [c for c in reader.connections if c.topic in wanted]

    def _deserialize(self, raw: Any, msgtype: str, topic: str, t: int) -> Any:
        try:
            return self.reader.deserialize(raw, self.names.get(msgtype, msgtype))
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
            if values is not None:  # None: a JointState message without the selected joints
                self.latest_action = _Latest(t, values, self.latest_action.serial + 1)
                if self.buf is not None:
                    self.sync.received += 1
        elif topic == spec.topics.state and self.states is not None:
            values = self.states(self._deserialize(raw, msgtype, topic, t))
            if values is not None:
                self.latest_state = _Latest(t, values, self.latest_state.serial + 1)
        elif topic == spec.topics.context:
            img = self._image(msgtype, t, raw, topic)
            self.latest_context = (t, self._preprocess(img, topic, t))
        if topic == spec.episodes.reset_topic:
            self.reset_pending = True
            self.latest_action = _Latest(serial=self.latest_action.serial)
            self.latest_state = _Latest(serial=self.latest_state.serial)

    # --- frames --------------------------------------------------------------------------------
    def _image(self, msgtype: str, t: int, raw: Any, topic: str, msg: Any = None) -> np.ndarray:
        try:
            return self._decode(msgtype, raw, topic, t, msg)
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

    def _decode(self, msgtype: str, raw: Any, topic: str, t: int, msg: Any = None
                ) -> np.ndarray:
        """The pixels of one image message (``msg``: the message, when already deserialised)."""
        depth_max_m = self.spec.images.depth_max_m
        if msg is None and not self.foreign and canonical(msgtype) == RAW_IMAGE:
            fields = _parse_raw_image(memoryview(raw), self.ros1)
            if fields is not None:  # the fast path: no copy of the pixels
                return decode_raw(*fields, depth_max_m=depth_max_m)
        if msg is None:
            msg = self._deserialize(raw, msgtype, topic, t)
        return decode_image(msgtype, msg, depth_max_m)

    def _preprocess(self, img: np.ndarray, topic: str, t: int) -> np.ndarray:
        try:
            return self.spec.preprocess(img)
        except ConvertError as exc:
            raise ConvertError(f"{self.path}: {topic} at {t} ns: {exc}") from exc

    def _frame(self, msgtype: str, t: int, raw: Any) -> _Frame:
        """Decode, preprocess and PNG-encode one image (runs in a worker thread)."""
        topic = self.spec.topics.image
        msg = None
        if canonical(msgtype) in COMPRESSED_IMAGE_TYPES:
            msg = self._deserialize(raw, msgtype, topic, t)  # once, whichever decode follows
            small = self._reduced_jpeg(msg.data)
            if small is not None:
                shape, img, pipeline = small
                try:
                    frame = pipeline(img)
                except ConvertError as exc:
                    raise ConvertError(f"{self.path}: {topic} at {t} ns: {exc}") from exc
                return shape, frame, encode_png_fast(frame)
        img = self._image(msgtype, t, raw, topic, msg)
        frame = self._preprocess(img, topic, t)
        return img.shape, frame, encode_png_fast(frame)

    def _reduced_jpeg(self, data: Any) -> tuple[tuple[int, ...], np.ndarray, Preprocess] | None:
        """A JPEG frame decoded at the coarsest scale the preprocessing allows (its full-size
        shape, the pixels, the pipeline for them); None when it is decoded in full.

        Decoding is most of a JPEG conversion, and the final resize throws most of the
        pixels away: libjpeg's scaled IDCT skips that work (see docs/performance.md).
        """
        header = jpeg_header(data)
        if header is None:
            return None
        height, width, components = header
        key = (width, height)
        if key not in self.reduced:  # one answer per image size (a bag has one)
            self.reduced[key] = self.spec.preprocess.reduced(width, height)
        factor, pipeline = self.reduced[key]
        img = decode_jpeg_reduced(data, factor) if factor > 1 else None
        if img is None:
            return None
        return (height, width, 3 if components == 3 else 1), img, pipeline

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
            shape, frame, png = fut.result()
            self._check_size(shape, index, t)
            assert self.buf is not None  # frames are pending only inside an episode
            self.buf.add_frame(t, frame, png)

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
        if self.actions is not None and self.delta:
            la = self.latest_action
            if la.values is not None and 0 <= t - la.time_ns <= self.max_age_ns:
                self.poses[step] = la
        elif self.actions is not None:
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
    def _pose_deltas(self, buf: EpisodeBuffer) -> None:
        """Actions of a pose stream: the change of the pose from each frame to the next."""
        assert self.actions is not None
        names = self.actions.names
        for step in range(len(buf) - 1):
            a, b = self.poses.get(step), self.poses.get(step + 1)
            if a is None or b is None or a.values is None or b.values is None:
                self.sync.dropped += 1
                continue
            buf.actions[step] = (b.time_ns, delta(names, a.values, b.values))
            self.sync.matched += 1
            self.sync.used.update((a.serial, b.serial))
            skew = max(buf.times_ns[step] - a.time_ns, buf.times_ns[step + 1] - b.time_ns)
            self.sync.max_skew_ns = max(self.sync.max_skew_ns, skew)
        self.poses = {}

    def _drop_episode(self) -> None:
        self.poses = {}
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
            if self.actions is not None and self.delta:
                self._pose_deltas(buf)
            if len(buf) < self.spec.episodes.min_frames:
                self.report.too_short += 1
                self.report.too_short_frames.append(len(buf))
                return
            self._publish(buf)
        finally:
            buf.close()

    def _publish(self, buf: EpisodeBuffer) -> None:
        spec = self.spec
        eid = episode_id("rosbag", self.spec_sha, self.index, buf.digest())
        sync = self.sync.report(self.max_age_ns, "delta" if self.delta else spec.sync.lookup)
        if spec.stream != STREAM_LABELLED:
            sync = {"frames": self.sync.frames}
        elif not buf.actions:
            s = self.sync
            why = self.actions.unmatched() if self.actions is not None else ""
            if why:
                raise ConvertError(f"{self.path}: episode {self.index} would be labelled "
                                   f"without a single action: {why}; fix --action-fields")
            raise ConvertError(
                f"{self.path}: episode {self.index} ({len(buf)} frames, bag time "
                f"{buf.times_ns[0]}..{buf.times_ns[-1]} ns) would be labelled without a single "
                f"action: sync matched {s.matched}, dropped {s.dropped}, "
                f"{s.received} {spec.topics.action} message(s) during it, max age "
                f"{spec.sync.max_age_s} s; raise [sync] max_age_s (--max-age-s), or check "
                "--action-topic")
        why = self.states.unmatched() if self.states is not None else ""
        if why:
            raise ConvertError(f"{self.path}: episode {self.index} would have no state: {why}; "
                               "fix [topics] state_fields in the spec")
        assert buf.shape is not None  # a buffer has at least one frame
        facts = EpisodeFacts(
            episode_id=eid, stream=spec.stream, domain=spec.domain,
            source=f"rosbag:{self.path.name}", spec_name=spec.name, spec_sha256=self.spec_sha,
            action_names=(tuple(f"delta.{n}" for n in self.actions.names) if self.delta
                          else self.actions.names) if self.actions is not None else (),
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
