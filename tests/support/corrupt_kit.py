"""Damaged copies of a good episode, for the tests of what readers refuse.

    bad = rewrite(good, tmp / "bad.mcap", episode={"image_shape": "[0, 64, 3]"})
    bad = rewrite(good, tmp / "x.mcap", status=None)            # no vpa.status record
    bad = rewrite(good, tmp / "x.mcap", step_of=lambda s: s + 4_000_000_000)

Every record of the source is written again through mcap's own writer (so the copy is a
valid MCAP file), with the changes asked for; the episode writer would refuse them.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from vpa.constants import META_EPISODE, META_STATUS
from vpa.log.scan import scan

_KEEP: Any = object()


def _patched(record: dict[str, str], changes: dict[str, str | None]) -> dict[str, str]:
    out = dict(record)
    for key, value in changes.items():
        if value is None:
            out.pop(key, None)
        else:
            out[key] = value
    return out


def rewrite(src: Path, dst: Path, *, episode: dict[str, str | None] | None = None,
            status: dict[str, str | None] | Any | None = _KEEP,
            step_of: Callable[[int], int] | None = None,
            attachment: bytes | None = None, drop_messages: bool = False) -> Path:
    """Copy episode ``src`` to ``dst`` with damage.

    Args:
        src: a good episode file.
        dst: where the copy goes.
        episode: ``vpa.episode`` keys to set (a string) or remove (None).
        status: ``vpa.status`` keys to set or remove; None drops the record.
        step_of: maps every message's sequence (its step).
        attachment: new bytes of every attachment (the CRC is recomputed: a consistent file).
        drop_messages: write no message at all.
    """
    s = scan(src)
    with dst.open("wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start(profile=s.header.profile if s.header else "", library="corrupt_kit")
        schema_ids = {sid: w.register_schema(sch.name, sch.encoding, sch.data)
                      for sid, sch in sorted(s.schemas.items())}
        channel_ids = {cid: w.register_channel(ch.topic, ch.message_encoding,
                                               schema_ids[ch.schema_id])
                       for cid, ch in sorted(s.channels.items())}
        for m in s.metadata:
            record = dict(m.metadata)
            if m.name == META_EPISODE and episode:
                record = _patched(record, episode)
            if m.name == META_STATUS and status is not _KEEP:
                if status is None:
                    continue
                record = _patched(record, status)
            w.add_metadata(m.name, record)
        for a in s.attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type,
                             attachment if attachment is not None else bytes(a.data))
        if not drop_messages:
            for m in s.messages:
                seq = step_of(m.sequence) if step_of else m.sequence
                w.add_message(channel_ids[m.channel_id], m.log_time, bytes(m.data),
                              m.publish_time, seq)
        w.finish()
    return dst


def flip_attachment_byte(path: Path, needle: bytes) -> None:
    """Change one byte of the attachment bytes ``needle`` in place, leaving its CRC stale."""
    data = bytearray(path.read_bytes())
    at = data.find(needle)
    assert at >= 0, f"{needle!r} not in {path}"
    data[at] ^= 0x01
    path.write_bytes(bytes(data))
