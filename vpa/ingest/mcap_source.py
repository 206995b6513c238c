"""MCAP files that are not ROS 2 bags: channels in protobuf or JSON (Foxglove's schemas,
``foxglove.CompressedImage``, ``foxglove.RawImage``), read with the ``mcap`` library.

rosbags reads MCAP channels of ROS 2 encodings only; a file with a protobuf or JSON channel is
read here instead, with the same small interface the converter uses of rosbags' ``AnyReader``
(``topics``, ``connections``, ``messages``, ``deserialize``, ``typestore.types``). Channels
in CDR with a ``ros2msg`` schema, in the same file, deserialise through rosbags.

    if is_foreign_mcap(path):
        with McapSource(path) as src:
            for conn, log_time_ns, raw in src.messages(src.connections):
                msg = src.deserialize(raw, conn.msgtype)
"""

from __future__ import annotations

import base64
import json
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace, TracebackType
from typing import IO, Any

from mcap.reader import make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from vpa.errors import ConvertError

ROS2_SCHEMA_ENCODINGS = ("ros2msg", "ros2idl", "omgidl", "")
"""Schema encodings rosbags reads in MCAP (with CDR messages); a file with any other channel
is one for :class:`McapSource`."""
_BYTES_FIELDS = ("data",)  # Foxglove JSON schemas give bytes as base64 strings


def is_foreign_mcap(path: Path) -> bool:
    """Whether ``path`` is one ``.mcap`` file with a channel rosbags does not read (protobuf,
    JSON, ...; False when it is anything else or does not read: rosbags then reports what is
    wrong)."""
    if path.suffix != ".mcap" or not path.is_file():
        return False
    try:
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # any failure: not ours to judge, rosbags reports it
        return False
    if summary is None:
        return False
    for c in summary.channels.values():
        schema = summary.schemas.get(c.schema_id)
        if c.message_encoding != "cdr" or (schema is not None
                                           and schema.encoding not in ROS2_SCHEMA_ENCODINGS):
            return True
    return False


@dataclass(frozen=True)
class McapConnection:
    """One channel, as the converter sees a connection."""

    id: int
    topic: str
    msgtype: str
    encoding: str


@dataclass(frozen=True)
class McapTopic:
    """A topic's type and message count (as rosbags' ``TopicInfo``)."""

    msgtype: str
    msgcount: int


class _Types:
    """The ``typestore.types`` the converter checks: every schema name of the file."""

    def __init__(self, names: Collection[str]) -> None:
        self.types = {n: None for n in names}


class McapSource:
    """An open MCAP file of protobuf / JSON / CDR channels.

    Args:
        path: the ``.mcap`` file.

    Raises:
        ConvertError: the file has no summary (truncated), or a schema does not load.
    """

    is2 = True

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: IO[bytes] | None = None
        self._decoders: dict[int, Any] = {}  # built on first use: a bad schema of a channel
        self._channels: dict[int, tuple[str, Any, str]] = {}  # not converted is no error
        self.connections: list[McapConnection] = []
        self.topics: dict[str, McapTopic] = {}

    def __enter__(self) -> McapSource:
        self.open()
        return self

    def __exit__(self, typ: type[BaseException] | None, value: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def open(self) -> None:
        """Read the summary and build a decoder per channel."""
        self._file = self.path.open("rb")
        self._reader = make_reader(self._file)
        summary = self._reader.get_summary()
        if summary is None:
            self.close()
            raise ConvertError(f"{self.path}: the MCAP file has no summary (truncated?)")
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        names = []
        for cid, ch in sorted(summary.channels.items()):
            schema = summary.schemas.get(ch.schema_id)
            name = schema.name if schema is not None else ""
            names.append(name)
            conn = McapConnection(cid, ch.topic, name, ch.message_encoding)
            self.connections.append(conn)
            self.topics[ch.topic] = McapTopic(name, counts.get(cid, 0))
            self._channels[cid] = (ch.message_encoding, schema, ch.topic)
        self.typestore = _Types(names)
        self._by_type = {c.msgtype: c.id for c in self.connections}

    def close(self) -> None:
        """Close the file."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def messages(self, connections: Collection[McapConnection] = ()
                 ) -> Iterator[tuple[McapConnection, int, bytes]]:
        """(connection, log time ns, message bytes) in log-time order."""
        by_id = {c.id: c for c in (connections or self.connections)}
        topics = sorted({c.topic for c in by_id.values()})
        for _, channel, message in self._reader.iter_messages(topics=topics,
                                                              log_time_order=True):
            conn = by_id.get(channel.id)
            if conn is not None:
                yield conn, message.log_time, message.data

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        """A message of ``msgtype`` (a schema name of this file) as an object with fields."""
        cid = self._by_type[msgtype]
        if cid not in self._decoders:
            self._decoders[cid] = _decoder(*self._channels[cid][:2], self.path,
                                           self._channels[cid][2])
        return self._decoders[cid](raw)


def _decoder(encoding: str, schema: Any, path: Path, topic: str) -> Any:
    """bytes → message object, for one channel."""
    name = schema.name if schema is not None else ""
    if encoding == "protobuf":
        cls = _protobuf_class(schema, path, topic)

        def parse(raw: bytes) -> Any:
            try:
                return cls.FromString(raw)
            except Exception as exc:  # protobuf's DecodeError, reported as bad bytes
                raise ValueError(f"protobuf {name} does not parse ({exc})") from exc

        return parse
    if encoding == "json":
        return _from_json
    if encoding == "cdr" and schema is not None and schema.encoding == "ros2msg":
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(schema.data.decode(), name))
        return lambda raw: store.deserialize_cdr(raw, name)

    def refuse(raw: bytes) -> Any:
        raise ConvertError(f"{path}: {topic} is in {encoding!r} with a {name!r} schema; this "
                           "file's channels can be read in protobuf, json, or cdr with a "
                           "ros2msg schema")

    return refuse


def _protobuf_class(schema: Any, path: Path, topic: str) -> Any:
    """The message class of a protobuf schema (a serialised ``FileDescriptorSet``)."""
    try:
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    except ImportError as exc:  # pragma: no cover - protobuf is installed with the extra
        raise ConvertError(f"{path}: {topic} is protobuf; install the `protobuf` package "
                           "(pip install 'vpa[bags]')") from exc
    try:
        fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
        pool = descriptor_pool.DescriptorPool()
        for fd in fds.file:
            pool.Add(fd)
        return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    except Exception as exc:  # protobuf raises many kinds for a bad schema
        raise ConvertError(f"{path}: the protobuf schema {schema.name!r} of {topic} does not "
                           f"load ({type(exc).__name__}: {exc})") from exc


def _from_json(raw: bytes) -> Any:
    """A JSON message as an object; base64 ``data`` becomes bytes."""
    d = json.loads(raw)
    if not isinstance(d, dict):
        raise ValueError(f"a JSON message must be an object, got {type(d).__name__}")
    for key in _BYTES_FIELDS:
        if isinstance(d.get(key), str):
            d[key] = base64.b64decode(d[key])
    return SimpleNamespace(**d)
