"""A fast read of a well-formed episode: MCAP records parsed straight from the file's bytes.

    msgs = read_chunks("datasets/bw/ab12.mcap")
    msgs.payloads("/observation/image")     # [(sequence, memoryview of the CDR bytes)]
    msgs.metadata                           # {name: [{key: value}]}

The hot path of ``vpa build`` (:func:`vpa.data.frames.read_episode`). It walks the top-level
records, decompresses each chunk (lz4, zstd or none) once, checks its CRC and cuts the inner
Message records out of the decompressed bytes as memoryviews, with no record object per
message; the mcap package's ``StreamReader`` spends about half of a cold read building those
objects (docs/findings.md). It reads only what the episode layer needs (channels, messages,
metadata), checks the chunk and data-section CRCs, and understands only files as our writer
makes them; anything it does not expect raises :class:`FastReadUnsupported`, and the caller
reads the file with the full scan (:mod:`vpa.log.scan`), which validates everything and names
the problem.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from vpa.log.scan import CrcError, check_crcs

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_ATTACHMENT, OP_METADATA, OP_DATA_END = 0x09, 0x0C, 0x0F

# MCAP record layouts (also read by vpa.ingest.mapped)
RECORD = struct.Struct("<BQ")  # opcode, length
MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
CHUNK = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc
U16 = struct.Struct("<H")
U32 = struct.Struct("<I")
U64 = struct.Struct("<Q")


class FastReadUnsupported(Exception):
    """The fast path does not handle this file (read it with the full scan instead)."""


@dataclass
class ChunkMessages:
    """What :func:`read_chunks` found.

    Attributes:
        topics: channel id → topic.
        messages: channel id → [(sequence, log time, payload)] in file order.
        metadata: metadata name → its records, in file order.
        attachments: (name, data) of every attachment, in file order (CRCs checked).
    """

    topics: dict[int, str] = field(default_factory=dict)
    messages: dict[int, list[tuple[int, int, memoryview]]] = field(default_factory=dict)
    metadata: dict[str, list[dict[str, str]]] = field(default_factory=dict)
    attachments: list[tuple[str, bytes]] = field(default_factory=list)

    def payloads(self, topic: str) -> list[tuple[int, int, memoryview]]:
        """(sequence, log time, payload) of every message on ``topic``, in file order."""
        out: list[tuple[int, int, memoryview]] = []
        for cid, name in self.topics.items():
            if name == topic:
                out.extend(self.messages.get(cid, ()))
        return out


def read_string(buf: memoryview, pos: int) -> tuple[str, int]:
    """An MCAP string (u32 length, UTF-8) at ``pos``, and the position after it."""
    (n,) = U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise FastReadUnsupported("string past its record")
    return bytes(buf[pos + 4 : end]).decode(), end


def _string_map(buf: memoryview, pos: int) -> tuple[dict[str, str], int]:
    (n,) = U32.unpack_from(buf, pos)
    pos += 4
    end = pos + n
    out: dict[str, str] = {}
    while pos < end:
        key, pos = read_string(buf, pos)
        out[key], pos = read_string(buf, pos)
    return out, end


def chunk_parts(buf: memoryview, body: int) -> tuple[str, memoryview, int, int]:
    """(compression, compressed records, uncompressed size, uncompressed CRC) of the Chunk
    record whose body starts at ``body``."""
    _, _, size, crc = CHUNK.unpack_from(buf, body)
    kind, p = read_string(buf, body + CHUNK.size)
    (n,) = U64.unpack_from(buf, p)
    return kind, buf[p + 8 : p + 8 + n], size, crc


def decompress(kind: str, data: memoryview, size: int) -> bytes:
    """The records of a chunk of compression ``kind`` ("", lz4, zstd) and uncompressed size
    ``size``; each codec raises its own error for corrupt data."""
    if kind == "":
        return bytes(data)
    if kind == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    if kind == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    raise FastReadUnsupported(f"compression {kind!r}")


def read_chunks(path: str | Path) -> ChunkMessages:
    """Channels, messages and metadata of a complete MCAP file, read in one pass.

    Raises:
        FastReadUnsupported: anything unexpected (a cut-short or corrupt file, a bad CRC, an
            unknown compression); :func:`vpa.log.scan.scan` reads it and says what is wrong.
        OSError: the file cannot be read.
    """
    data = Path(path).read_bytes()
    if not data.startswith(MAGIC) or not data.endswith(MAGIC):
        raise FastReadUnsupported("no MCAP magic at both ends")
    buf = memoryview(data)
    out = ChunkMessages()
    try:
        check_crcs(data)  # attachments and the summary: outside what _records reads
        _records(buf, len(MAGIC), len(buf) - len(MAGIC), out, top=True)
    except (struct.error, UnicodeDecodeError, RuntimeError, ValueError, CrcError) as exc:
        raise FastReadUnsupported(f"{type(exc).__name__}: {exc}") from exc
    return out


def _records(buf: memoryview, pos: int, stop: int, out: ChunkMessages, *, top: bool) -> None:
    """Parse records in ``buf[pos:stop]`` into ``out`` (chunks recursively)."""
    messages = out.messages
    unpack_record, unpack_message = RECORD.unpack_from, MESSAGE.unpack_from
    while pos < stop:
        op, length = unpack_record(buf, pos)
        body = pos + 9
        end = body + length
        if end > stop:
            raise FastReadUnsupported(f"record 0x{op:02x} at {pos} runs past its section")
        if op == OP_MESSAGE:
            cid, seq, log_time, _ = unpack_message(buf, body)
            bucket = messages.get(cid)
            if bucket is None:
                bucket = messages[cid] = []
            bucket.append((seq, log_time, buf[body + 22 : end]))
        elif op == OP_CHUNK:
            if not top:
                raise FastReadUnsupported("a chunk inside a chunk")
            kind, data, size, crc = chunk_parts(buf, body)
            raw = decompress(kind, data, size)
            if len(raw) != size or (crc and zlib.crc32(raw) != crc):
                raise FastReadUnsupported(f"chunk at {pos}: size or CRC mismatch")
            _records(memoryview(raw), 0, len(raw), out, top=False)
        elif op == OP_CHANNEL:
            (cid,) = U16.unpack_from(buf, body)
            topic, _ = read_string(buf, body + 4)
            out.topics.setdefault(cid, topic)
        elif op == OP_ATTACHMENT and top:
            p = body + 16  # after log time and create time
            name, p = read_string(buf, p)
            _, p = read_string(buf, p)  # media type
            (n,) = U64.unpack_from(buf, p)
            out.attachments.append((name, bytes(buf[p + 8 : p + 8 + n])))
        elif op == OP_METADATA and top:
            name, p = read_string(buf, body)
            record, _ = _string_map(buf, p)
            out.metadata.setdefault(name, []).append(record)
        elif op == OP_DATA_END and top:
            (crc,) = U32.unpack_from(buf, body)
            if crc and zlib.crc32(buf[:pos]) != crc:
                raise FastReadUnsupported("data section CRC mismatch")
            return  # the summary section repeats what the data section had
        pos = end
    if top:
        raise FastReadUnsupported("no DataEnd record")
