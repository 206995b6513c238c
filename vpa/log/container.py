"""The container layer: one crash-safe MCAP file with ros2msg schemas.

Knows bytes, channels and schemas; nothing about episodes. The file is written as
``<stem>.mcap.partial``, flushed to the OS at the caller's pace (chunks are closed on flush, so
a killed process loses at most the messages since the last flush), and on ``close()``
finished, fsynced and published as ``<stem>.mcap`` with ``os.link`` (which, unlike rename,
refuses to replace an existing file) before the partial name is removed.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import BinaryIO

from mcap.writer import CompressionType, Writer

from vpa import __version__
from vpa.constants import MCAP_PROFILE, MESSAGE_ENCODING, PARTIAL_SUFFIX, SCHEMA_ENCODING
from vpa.errors import LogWriteError

COMPRESSION = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4,
               "zstd": CompressionType.ZSTD}
LIBRARY = f"vpa {__version__}"


def partial_path(final: Path) -> Path:
    """``x.mcap`` → ``x.mcap.partial``."""
    return final.with_name(final.name + ".partial")


def final_path(partial: Path) -> Path:
    """``x.mcap.partial`` → ``x.mcap``."""
    if not partial.name.endswith(PARTIAL_SUFFIX):
        raise LogWriteError(f"{partial}: not a {PARTIAL_SUFFIX} file")
    return partial.with_name(partial.name[: -len(".partial")])


def publish(partial: Path, final: Path) -> None:
    """Give a finished, fsynced partial file its final name without ever overwriting.

    Raises:
        LogWriteError: ``final`` already exists.
    """
    try:
        os.link(partial, final)
    except FileExistsError as exc:
        raise LogWriteError(f"{final} already exists; recorded data is never overwritten "
                            f"(the new episode stays at {partial})") from exc
    except OSError:  # file systems without hard links: check-then-rename
        if final.exists():
            raise LogWriteError(f"{final} already exists; recorded data is never overwritten"
                                ) from None
        os.rename(partial, final)
        fsync_dir(final.parent)
        return
    partial.unlink()
    fsync_dir(final.parent)


def fsync_dir(folder: Path) -> None:
    """Make a rename/link in ``folder`` durable (best effort: not every file system can)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


class McapFile:
    """A crash-safe MCAP writer for one file; channels keyed by topic.

    Args:
        final: the path the finished file will have (``.mcap``).
        compression: chunk compression, one of ``none``, ``lz4``, ``zstd``.

    Raises:
        LogWriteError: the final or partial file already exists, or the folder is missing.
    """

    def __init__(self, final: Path, compression: str = "lz4") -> None:
        if compression not in COMPRESSION:
            raise LogWriteError(f"compression {compression!r} is not one of {sorted(COMPRESSION)}")
        self.final = Path(final)
        self.partial = partial_path(self.final)
        if self.final.exists():
            raise LogWriteError(f"{self.final} already exists; recorded data is never overwritten")
        if not self.final.parent.is_dir():
            raise LogWriteError(f"{self.final.parent} is not a folder; create it first")
        try:
            self._stream: BinaryIO = open(self.partial, "xb")  # noqa: SIM115 - closed in close()
        except FileExistsError as exc:
            raise LogWriteError(f"{self.partial} already exists (another recorder, or a crash: "
                                f"run `vpa recover {self.partial}`)") from exc
        # Chunks are closed by flush(), not by size: a huge chunk_size.
        self._writer = Writer(self._stream, chunk_size=1 << 30,
                              compression=COMPRESSION[compression])
        self._writer.start(profile=MCAP_PROFILE, library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.closed = False

    def channel(self, topic: str, msgtype: str, schema: bytes) -> int:
        """The channel id of ``topic``, registering it (and its schema) on first use."""
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(msgtype)
            if sid is None:
                sid = self._writer.register_schema(msgtype, SCHEMA_ENCODING, schema)
                self._schemas[msgtype] = sid
            cid = self._writer.register_channel(topic, MESSAGE_ENCODING, sid)
            self._channels[topic] = cid
        return cid

    def message(self, channel_id: int, data: bytes, log_time_ns: int, sequence: int) -> None:
        """Append one encoded message."""
        self._writer.add_message(channel_id, log_time_ns, data, log_time_ns, sequence)

    def metadata(self, name: str, record: dict[str, str]) -> None:
        """Append a metadata record (written through at once)."""
        self._writer.add_metadata(name, record)

    def attachment(self, name: str, media_type: str, data: bytes, time_ns: int) -> None:
        """Append an attachment (written through at once)."""
        self._writer.add_attachment(time_ns, time_ns, name, media_type, data)

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (survives a killed process)."""
        self._writer.flush()

    def close(self) -> Path:
        """Finish the file (summary, footer), fsync and publish it under its final name."""
        self._check_open()
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        self.closed = True
        publish(self.partial, self.final)
        return self.final

    def abort(self) -> Path:
        """Stop writing, keep what was flushed as a ``.partial`` (never published)."""
        if not self.closed:
            with contextlib.suppress(Exception):
                self._writer.flush()
            self._stream.close()
            self.closed = True
        return self.partial

    def _check_open(self) -> None:
        if self.closed:
            raise LogWriteError(f"{self.final}: already closed")
