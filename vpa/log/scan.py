"""Sequential scan of any MCAP file into memory, tolerant of a cut-off tail on request.

The one read path of the container layer: the episode reader, ``vpa info`` and recovery all
use it. A scan never raises anything but :class:`LogReadError`.
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from vpa.errors import LogReadError

try:  # a corrupt compressed chunk fails inside the decompressor, with its own error types
    from zstandard import ZstdError as _ZstdError
except ImportError:  # pragma: no cover - zstandard comes with mcap
    _ZstdError = RuntimeError  # type: ignore[misc,assignment]

MAGIC = b"\x89MCAP0\r\n"


_OP_ATTACHMENT = 0x09
_OP_FOOTER = 0x02


class CrcError(Exception):
    """An attachment or summary whose CRC does not match its bytes (mcap's stream reader
    does not check these)."""


def check_crcs(data: bytes) -> None:
    """Check what mcap's stream reader does not, raising :class:`CrcError`: each attachment's
    CRC (over its body up to the CRC field) and the summary section's CRC in the footer; 0
    means none was computed.
    Attachments live outside chunks, so a walk over the top-level records finds them; it
    stops quietly where the file is cut (the record scan names that)."""
    pos = len(MAGIC)
    while pos + 9 <= len(data):
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + 9 + length
        if end > len(data):
            return
        if op == _OP_FOOTER and length >= 20:
            summary_start, _, crc = struct.unpack_from("<QQI", data, pos + 9)
            if crc != 0 and summary_start:
                actual = zlib.crc32(memoryview(data)[summary_start : pos + 9 + 16])
                if actual != crc:
                    raise CrcError(f"the summary section fails its CRC ({actual:#010x}, "
                                   f"recorded {crc:#010x}); its bytes were altered")
            return
        if op == _OP_ATTACHMENT:
            _check_attachment_crc(memoryview(data)[pos + 9 : end])
        pos = end


def _check_attachment_crc(body: memoryview) -> None:
    """The CRC of one Attachment record's body. The fields are walked (log and create time,
    name, media type, data) because a record may carry padding after its CRC, which later
    format versions may fill."""
    try:
        at = 16
        (name_len,) = struct.unpack_from("<I", body, at)
        name = bytes(body[at + 4 : at + 4 + name_len]).decode("utf-8", "replace")
        at += 4 + name_len
        (media_len,) = struct.unpack_from("<I", body, at)
        at += 4 + media_len
        (data_len,) = struct.unpack_from("<Q", body, at)
        at += 8 + data_len
        (crc,) = struct.unpack_from("<I", body, at)
    except struct.error:
        return  # a record too short for its fields: the record scan names it
    actual = zlib.crc32(body[:at])
    if crc != 0 and actual != crc:
        raise CrcError(f"attachment {name!r} fails its CRC ({actual:#010x}, "
                       f"recorded {crc:#010x}); its bytes were altered")


@dataclass
class Scan:
    """Everything a scan found, in file order.

    Attributes:
        path: the file scanned.
        header: the Header record (None when the file ended before it).
        schemas / channels: by id (the summary section's copies merged in).
        messages: every Message record, in file order.
        metadata / attachments: in file order.
        complete: True when the scan reached the footer and closing magic.
        error: why the scan stopped early (empty when complete).
        size_bytes: file size.
    """

    path: Path
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    complete: bool = False
    data_end: bool = False
    error: str = ""
    size_bytes: int = 0

    def topic_of(self, channel_id: int) -> str:
        """Topic of a channel id ('' when the channel record is missing)."""
        ch = self.channels.get(channel_id)
        return ch.topic if ch else ""

    def metadata_named(self, name: str) -> list[dict[str, str]]:
        """The records of every metadata entry called ``name``, in file order."""
        return [dict(m.metadata) for m in self.metadata if m.name == name]


def scan(path: str | Path, *, allow_truncated: bool = False) -> Scan:
    """Read every record of an MCAP file.

    Args:
        path: the file.
        allow_truncated: keep what was read when the file is cut short or its tail is garbage
            (for ``.partial`` files and recovery) instead of raising.

    Returns:
        The records found.

    Raises:
        LogReadError: not an MCAP file, unreadable, or (unless ``allow_truncated``) cut short.
    """
    p = Path(path)
    if p.exists() and not p.is_file():  # a FIFO or device would block or never end
        what = "a folder" if p.is_dir() else "not a regular file (a FIFO, socket or device)"
        raise LogReadError(f"{p}: {what}; give an .mcap file")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise LogReadError(f"{p}: cannot read ({exc.strerror or exc})") from exc
    out = Scan(path=p, size_bytes=len(data))
    if not data.startswith(MAGIC):
        what = "empty file" if not data else f"starts with {data[:8]!r}"
        raise LogReadError(f"{p}: not an MCAP file ({what}); expected the MCAP magic")
    reader = StreamReader(io.BytesIO(data), validate_crcs=True)
    try:
        check_crcs(data)
        for rec in reader.records:
            if isinstance(rec, Message):
                out.messages.append(rec)
            elif isinstance(rec, Schema):
                out.schemas.setdefault(rec.id, rec)
            elif isinstance(rec, Channel):
                out.channels.setdefault(rec.id, rec)
            elif isinstance(rec, Metadata):
                out.metadata.append(rec)
            elif isinstance(rec, Attachment):
                out.attachments.append(rec)
            elif isinstance(rec, Header):
                out.header = rec
            elif isinstance(rec, DataEnd):
                out.data_end = True
            elif isinstance(rec, Footer):
                pass
        out.complete = True
    except (McapError, ValueError, struct.error, EOFError, MemoryError, IndexError,
            KeyError, UnicodeDecodeError, OverflowError, RuntimeError, _ZstdError,
            CrcError) as exc:
        out.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        if isinstance(exc, CrcError) and not allow_truncated:
            raise LogReadError(f"{p}: {exc}; the file is corrupt: restore it from a copy"
                               ) from None
        if not allow_truncated:
            raise LogReadError(f"{p}: MCAP file is cut short or corrupt after "
                               f"{len(out.messages)} messages ({out.error}); if it is a crashed "
                               f"recording, run `vpa recover`") from exc
    return out
