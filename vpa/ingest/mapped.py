"""The messages of a ROS 1 bag or a ROS 2 MCAP bag without copying them: views of a memory map.

    stream = mcap_messages(Path("run.mcap"), conns)   # None: read it with rosbags
    stream = ros1_messages(reader, conns)             # (an open AnyReader on a .bag)
    for conn, log_time_ns, raw in stream: ...         # raw: a memoryview of the message bytes

rosbags' readers copy each message two or three times (the chunk into bytes, the record into
a BytesIO, its payload out of it); for a bag of raw camera images that is most of a
conversion's reading (docs/performance.md, Conversion). These map the file and yield each
wanted message as a view of the map (of the decompressed chunk when it is compressed), in the
order rosbags yields them:

- MCAP: the chunk index of the file's summary; every chunk's messages sorted by log time
  (stable), chunks merged by (log time, chunk offset). One ``.mcap`` file with a summary and
  chunk index, channels of distinct topics, chunks of no, zstd or lz4 compression.
- ROS 1: the index rosbags read when it opened the bag (its per-connection index entries,
  merged by time as it merges them); chunks of any compression rosbags reads.

For anything else they return None and the caller uses rosbags. A chunk that is cut short,
fails its CRC or does not parse raises :class:`MappedBagError` when it is reached.
"""

from __future__ import annotations

import heapq
import mmap
import struct
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader

from vpa.log.chunks import (
    MESSAGE,
    OP_CHUNK,
    OP_MESSAGE,
    RECORD,
    U32,
    chunk_parts,
    decompress,
)

COMPRESSIONS = ("", "zstd", "lz4")


class MappedBagError(Exception):
    """A chunk of the bag is cut short or corrupt."""


# --- ROS 1 ---------------------------------------------------------------------------------------

_ROS1_MSGDATA, _ROS1_CONNECTION = 2, 7


def ros1_messages(reader: Any, conns: Sequence[Any]
                  ) -> Iterator[tuple[Any, int, memoryview]] | None:
    """The messages of ``conns`` of an open rosbags ``AnyReader`` on one ROS 1 bag, or None
    when the reader is not one this handles (more than one bag, or a rosbags without the
    index it keeps)."""
    try:
        (r1,) = reader.readers
        indexes = [r1.indexes[c.id] for c in conns]
        chunks = r1.chunks
        path = Path(r1.path)
        from rosbags.rosbag1.reader import Compression, decompressors

        identity = decompressors[Compression.NONE.value]
        if not all(c.owner is r1 for c in conns):
            return None
        with path.open("rb") as f:
            if not f.seek(0, 2):
                return None
            view = memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))
    except (AttributeError, ImportError, KeyError, TypeError, ValueError, OSError):
        return None
    by_id = {c.id: c for c in conns}
    return _ros1(view, heapq.merge(*indexes), chunks, identity, by_id)


def _ros1(view: memoryview, entries: Iterator[Any], chunks: dict[int, Any], identity: Any,
          by_id: dict[int, Any]) -> Iterator[tuple[Any, int, memoryview]]:
    current, data = -1, view[:0]
    for entry in entries:
        try:
            if entry.chunk_pos != current:
                chunk = chunks[entry.chunk_pos]
                body = view[chunk.datapos : chunk.datapos + chunk.datasize]
                if len(body) != chunk.datasize:
                    raise MappedBagError(f"the chunk at byte {entry.chunk_pos} is cut short")
                data = body if chunk.decompressor is identity else memoryview(
                    chunk.decompressor(bytes(body)))
                current = entry.chunk_pos
            pos = entry.offset
            while True:
                (hlen,) = U32.unpack_from(data, pos)
                fields = _ros1_header(data[pos + 4 : pos + 4 + hlen])
                pos += 4 + hlen
                (dlen,) = U32.unpack_from(data, pos)
                pos += 4
                op = bytes(fields.get(b"op", b""))
                if op != bytes([_ROS1_CONNECTION]):
                    break
                pos += dlen
            if op != bytes([_ROS1_MSGDATA]) or pos + dlen > len(data):
                raise MappedBagError(f"no message record where the index of the chunk at "
                                     f"byte {entry.chunk_pos} points")
            (cid,) = U32.unpack_from(fields[b"conn"])
        except (struct.error, KeyError, ValueError, RuntimeError, OSError) as exc:
            raise MappedBagError(f"the chunk at byte {entry.chunk_pos} does not parse "
                                 f"({type(exc).__name__}: {exc})") from exc
        yield by_id[cid], entry.time, data[pos : pos + dlen]


def _ros1_header(buf: memoryview) -> dict[bytes, memoryview]:
    """The fields (``name=value``, each with a 4-byte length) of a ROS 1 record header."""
    out = {}
    pos, stop = 0, len(buf)
    while pos < stop:
        (n,) = U32.unpack_from(buf, pos)
        field = buf[pos + 4 : pos + 4 + n]
        eq = bytes(field[:32]).find(b"=")
        if eq < 0 or pos + 4 + n > stop:
            raise MappedBagError("a record header field without '='")
        out[bytes(field[:eq])] = field[eq + 1 :]
        pos += 4 + n
    return out


# --- ROS 2 MCAP ----------------------------------------------------------------------------------


def mcap_file(bag: Path) -> Path | None:
    """The one ``.mcap`` file of a ROS 2 bag (the file itself, or the only one in its
    folder); None when there is not exactly one."""
    if bag.is_file():
        return bag if bag.suffix == ".mcap" else None
    files = sorted(bag.glob("*.mcap"))
    return files[0] if len(files) == 1 and (bag / "metadata.yaml").is_file() else None


def mcap_messages(path: Path, conns: Sequence[Any]
                     ) -> Iterator[tuple[Any, int, memoryview]] | None:
    """The messages of ``conns`` (rosbags connections, by topic) in ``path``, or None when
    the file is not one this reader handles (see the module docstring)."""
    by_topic = {c.topic: c for c in conns}
    if len(by_topic) != len(conns):
        return None
    try:
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
            if summary is None or not summary.chunk_indexes:
                return None
            if len({c.topic for c in summary.channels.values()}) != len(summary.channels):
                return None  # one topic on two channels: leave the matching to rosbags
            wanted = {cid: by_topic[ch.topic] for cid, ch in summary.channels.items()
                      if ch.topic in by_topic}
            chunks = sorted((ci for ci in summary.chunk_indexes
                             if wanted.keys() & ci.message_index_offsets.keys()),
                            key=lambda ci: ci.chunk_start_offset)
            if any(ci.compression not in COMPRESSIONS for ci in chunks):
                return None
            size = f.seek(0, 2)
            view = memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)) if size else None
    except (OSError, McapError, ValueError, KeyError, struct.error, EOFError):
        return None
    if view is None:
        return None
    return _merged(view, chunks, wanted)


def _merged(view: memoryview, chunks: Sequence[Any], wanted: dict[int, Any]
            ) -> Iterator[tuple[Any, int, memoryview]]:
    # Each chunk's generator first yields a marker at its start time, so that heapq.merge
    # decompresses a chunk only when its messages are due (as rosbags does).
    sources = [_chunk_messages(view, ci, wanted) for ci in chunks]
    for log_time, _, conn, data in heapq.merge(*sources, key=lambda m: (m[0], m[1])):
        if conn is not None:
            yield conn, log_time, data


def _chunk_messages(view: memoryview, ci: Any, wanted: dict[int, Any]
                    ) -> Iterator[tuple[int, int, Any, memoryview]]:
    offset = int(ci.chunk_start_offset)
    yield int(ci.message_start_time), offset, None, view[:0]
    try:
        op, length = RECORD.unpack_from(view, offset)
        body = offset + 9
        if op != OP_CHUNK or body + length > len(view):
            raise MappedBagError(f"no chunk record at byte {offset}")
        kind, data, usize, crc = chunk_parts(view, body)
        raw = _records(kind, data, usize)
        if len(raw) != usize or (crc and zlib.crc32(raw) != crc):
            raise MappedBagError(f"the chunk at byte {offset} fails its size or CRC check")
        records = memoryview(raw) if not isinstance(raw, memoryview) else raw
        found = []
        pos, stop = 0, len(records)
        unpack_record, unpack_message = RECORD.unpack_from, MESSAGE.unpack_from
        while pos < stop:
            op, length = unpack_record(records, pos)
            end = pos + 9 + length
            if end > stop:
                raise MappedBagError(f"a record of the chunk at byte {offset} runs past it")
            if op == OP_MESSAGE:
                cid, _, log_time, _ = unpack_message(records, pos + 9)
                conn = wanted.get(cid)
                if conn is not None:
                    found.append((log_time, offset, conn, records[pos + 9 + 22 : end]))
            pos = end
    except (struct.error, UnicodeDecodeError, ValueError, RuntimeError) as exc:
        raise MappedBagError(f"the chunk at byte {offset} does not parse ({exc})") from exc
    found.sort(key=lambda m: m[0])  # stable: messages of one time stay in file order
    yield from found


def _records(kind: str, data: memoryview, size: int) -> bytes | memoryview:
    """A chunk's records: a view of the map when it is not compressed."""
    if kind == "":
        return data
    try:
        return decompress(kind, data, size)
    except Exception as exc:  # each codec raises its own error type for corrupt input
        raise MappedBagError(f"a {kind} chunk does not decompress ({exc})") from exc
