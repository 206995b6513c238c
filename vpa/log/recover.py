"""Recovery: turn a crashed recording's ``<id>.mcap.partial`` into a valid episode.

    recover(Path("datasets/bw/ab12.mcap.partial"))   # → datasets/bw/ab12.mcap, status recovered

The partial is scanned as far as it is readable; every complete message (a message in a chunk
that reached the disk whole) is rewritten with its original log time and sequence (= step),
together with the ``vpa.episode`` facts and the attachments, into a new file that ends with a
``vpa.status`` record of status ``recovered``. The new file is written under a temporary name,
finished, fsynced, read back, and published with the no-overwrite rule of the container layer;
only then is the partial removed. Nothing existing is ever overwritten. A partial without a
complete observation frame holds no step: it is refused and left as it is.

One recovery of a partial runs at a time (an advisory lock on the partial, which the kernel
drops when the process dies); the temporary files a killed recovery left are removed by the
next one, so a kill never blocks a retry.

A partial beside an existing complete episode holding the same recording is a *leftover* of a
crash between publishing and removing the partial; it is removed only on request
(``force_remove_leftover``), and only when the episode really holds that recording.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from vpa.constants import (
    MESSAGE_ENCODING,
    META_EPISODE,
    META_STATUS,
    PARTIAL_SUFFIX,
    SCHEMA_ENCODING,
    STATUS_RECOVERED,
    STATUSES,
    TOPIC_IMAGE,
)
from vpa.errors import LogReadError, LogWriteError
from vpa.log.container import McapFile, final_path, fsync_dir, partial_path, publish
from vpa.log.metadata import EpisodeFacts
from vpa.log.scan import MAGIC, Scan, scan
from vpa.log.writer import status_record

ACTION_RECOVERED = "recovered"
ACTION_REMOVED_LEFTOVER = "removed-leftover"
TEMP_SUFFIX = ".recovering"  # <id>.mcap.recovering: neither an episode nor a partial by name
FLUSH_EVERY_MESSAGES = 1024

_Key = tuple[str, int, int, bytes]  # topic, sequence, log time, data


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover_partial` did.

    Attributes:
        partial: the ``.partial`` it was given (gone afterwards).
        episode: the episode file (new, or the existing one a leftover belonged to).
        action: ``recovered`` or ``removed-leftover``.
        messages: messages in the episode.
        steps: steps in the episode (highest step + 1).
        dropped: complete messages left out because their channel or schema record was lost.
        stop_reason: why the scan of the partial stopped ('' when it read to the end).
    """

    partial: Path
    episode: Path
    action: str
    messages: int
    steps: int
    dropped: int = 0
    stop_reason: str = ""


def recover(partial: str | Path, *, force_remove_leftover: bool = False,
            compression: str = "lz4") -> Path:
    """Turn ``<id>.mcap.partial`` into the valid episode ``<id>.mcap`` (status ``recovered``).

    Args:
        partial: the unfinished recording.
        force_remove_leftover: when ``<id>.mcap`` already exists, is complete and holds this
            very recording, delete the partial instead of refusing.
        compression: chunk compression of the new file.

    Returns:
        The episode file.

    Raises:
        LogReadError: not a ``.partial``, not MCAP, no ``vpa.episode`` record (the recording
            died before its header: nothing is recoverable), or no complete observation frame
            (no step: the partial is left as it is).
        LogWriteError: ``<id>.mcap`` already exists (a leftover partial, or a different file),
            another recovery of the partial is running, or the new file could not be written
            or verified.
    """
    return recover_partial(partial, force_remove_leftover=force_remove_leftover,
                           compression=compression).episode


def recover_partial(partial: str | Path, *, force_remove_leftover: bool = False,
                    compression: str = "lz4") -> Recovery:
    """:func:`recover`, reporting what was kept. Same arguments and errors."""
    p = Path(partial)
    if not p.name.endswith(PARTIAL_SUFFIX):
        raise LogReadError(f"{p}: not a {PARTIAL_SUFFIX} file; `vpa recover` turns an "
                           "unfinished recording into an episode (a finished .mcap needs nothing)")
    if not p.is_file():
        raise LogReadError(f"{p}: no such file")
    final = final_path(p)
    with _exclusive(p):
        temp = final.with_name(final.name + TEMP_SUFFIX)
        for q in (temp, partial_path(temp)):  # left by a killed recovery: we hold the lock
            with contextlib.suppress(FileNotFoundError):
                q.unlink()
        if final.exists() or final.is_symlink():
            return _leftover(p, final, force_remove_leftover)
        return _recover(p, final, temp, compression)


@contextlib.contextmanager
def _exclusive(p: Path) -> Iterator[None]:
    """Hold an advisory lock on the partial: one recovery of it at a time. The kernel drops
    the lock when the process dies, so a killed recovery never blocks the next one."""
    try:
        fd = os.open(p, os.O_RDONLY)
    except OSError as exc:
        raise LogReadError(f"{p}: cannot open ({exc.strerror or exc})") from exc
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise LogWriteError(f"{p}: another `vpa recover` of it is running; wait for it"
                                ) from None
        yield
    finally:
        os.close(fd)


def _recover(p: Path, final: Path, temp: Path, compression: str) -> Recovery:
    s = _scan_partial(p)
    facts_record = s.metadata_named(META_EPISODE)[0]
    for ch in s.channels.values():
        sch = s.schemas.get(ch.schema_id)
        if ch.message_encoding != MESSAGE_ENCODING or (
                sch is not None and sch.encoding != SCHEMA_ENCODING):
            raise LogReadError(
                f"{p}: channel {ch.topic!r} is {ch.message_encoding!r}/"
                f"{sch.encoding if sch else 'no schema'!r}, not {MESSAGE_ENCODING}/"
                f"{SCHEMA_ENCODING}; not a vpa recording, nothing was changed")

    kept, dropped = _kept(s)
    if not any(topic == TOPIC_IMAGE for topic, _, _, _ in kept):
        raise LogReadError(f"{p}: holds no step (no complete {TOPIC_IMAGE} message of "
                           f"{len(kept)} complete messages), so nothing is recoverable; the "
                           "partial is left as it is (delete it if the recording is of no use)")
    steps = max((seq for _, seq, _, _ in kept), default=-1) + 1
    f = McapFile(temp, compression=compression)
    try:
        f.metadata(META_EPISODE, facts_record)
        for a in s.attachments:
            f.attachment(a.name, a.media_type, bytes(a.data), a.log_time)
        ids: dict[str, int] = {}
        for _, ch in sorted(s.channels.items()):
            sch = s.schemas.get(ch.schema_id)
            if sch is not None:
                ids[ch.topic] = f.channel(ch.topic, sch.name, bytes(sch.data))
        for i, (topic, seq, log_time, data) in enumerate(kept):
            f.message(ids[topic], data, log_time, seq)
            if (i + 1) % FLUSH_EVERY_MESSAGES == 0:
                f.flush()
        for m in s.metadata:
            if m.name not in (META_EPISODE, META_STATUS):
                f.metadata(m.name, dict(m.metadata))
        record = status_record(STATUS_RECOVERED, steps, len(kept))
        record.update(recovered_from=p.name, dropped=str(dropped), scan_stop=s.error)
        f.metadata(META_STATUS, record)
        f.close()  # publishes <id>.mcap.recovering
    except BaseException:
        f.abort()
        with contextlib.suppress(OSError):
            f.partial.unlink()
        raise
    try:
        check = scan(temp)
        if len(check.messages) != len(kept):
            raise LogWriteError(f"{temp}: read back {len(check.messages)} messages, wrote "
                                f"{len(kept)}")
    except (LogReadError, LogWriteError) as exc:
        with contextlib.suppress(OSError):
            temp.unlink()
        raise LogWriteError(f"{p}: the recovered file did not verify ({exc}); the partial is "
                            "untouched") from exc
    publish(temp, final)  # refuses if <id>.mcap appeared meanwhile; temp stays then
    with contextlib.suppress(FileNotFoundError):  # removed meanwhile: nothing left to do
        p.unlink()
    fsync_dir(p.parent)
    return Recovery(p, final, ACTION_RECOVERED, len(kept), steps, dropped, s.error)


def _scan_partial(p: Path) -> Scan:
    """Scan a partial, naming the case where the recording died before its header."""
    died = (f"the recording died before it wrote its {META_EPISODE} header, so nothing is "
            f"recoverable; delete {p.name}")
    size = p.stat().st_size
    if size == 0:
        raise LogReadError(f"{p}: empty file; {died}")
    if size <= len(MAGIC):
        with open(p, "rb") as fh:
            if MAGIC.startswith(fh.read()):
                raise LogReadError(f"{p}: only {size} bytes of MCAP magic; {died}")
    s = scan(p, allow_truncated=True)
    if not s.metadata_named(META_EPISODE):
        extra = (f" (and it has {len(s.messages)} messages without one: not a vpa recording?)"
                 if s.messages else "")
        raise LogReadError(f"{p}: no {META_EPISODE} record; {died}{extra}")
    facts = EpisodeFacts.from_record(s.metadata_named(META_EPISODE)[0], where=str(p))
    stem = p.name[: -len(PARTIAL_SUFFIX)]
    if facts.episode_id != stem:  # the episode would be refused by every reader
        raise LogReadError(f"{p}: episode_id {facts.episode_id!r} differs from the file name; "
                           f"rename it {facts.episode_id}{PARTIAL_SUFFIX} and recover that "
                           "(nothing was changed)")
    return s


def _kept(s: Scan) -> tuple[list[_Key], int]:
    """The complete messages whose channel and schema are known, and how many were not."""
    kept: list[_Key] = []
    dropped = 0
    for m in s.messages:
        ch = s.channels.get(m.channel_id)
        if ch is None or ch.schema_id not in s.schemas:
            dropped += 1
            continue
        kept.append((ch.topic, m.sequence, m.log_time, bytes(m.data)))
    return kept, dropped


def _leftover(p: Path, final: Path, force: bool) -> Recovery:
    """``<id>.mcap`` exists: remove the partial only if the episode holds this recording."""
    keep = "nothing was changed or removed"
    try:
        done = scan(final)
    except LogReadError as exc:
        raise LogWriteError(f"{final} already exists but is not a complete MCAP file ({exc}); "
                            f"{keep}; move one of the two aside") from exc
    status = done.metadata_named(META_STATUS)
    status_value = status[-1].get("status", "") if status else ""
    if not done.metadata_named(META_EPISODE) or status_value not in STATUSES:
        raise LogWriteError(f"{final} already exists and is not a complete vpa episode "
                            f"(status {status_value or 'missing'!r}); {keep}; move one aside")
    if not (_same_bytes(p, final) or _is_recovery_of(p, done)):
        raise LogWriteError(f"{final} already exists and holds a different recording than "
                            f"{p.name}; {keep}; rename one of them")
    if not force:
        raise LogWriteError(
            f"{p}: a leftover: {final.name} already exists, is a complete episode (status "
            f"{status_value}) and holds this recording, so the crash came after it was published "
            f"and before the partial was removed; delete the partial with "
            f"`vpa recover --force-remove-leftover {p}`")
    p.unlink()
    fsync_dir(p.parent)
    try:
        steps = int(status[-1].get("steps", "0"))
    except ValueError:
        steps = 0
    return Recovery(p, final, ACTION_REMOVED_LEFTOVER, len(done.messages), steps)


def _same_bytes(a: Path, b: Path) -> bool:
    """The same file (hard link left by a crash inside publish) or an identical copy."""
    try:
        if os.path.samefile(a, b):
            return True
        return a.stat().st_size == b.stat().st_size and a.read_bytes() == b.read_bytes()
    except OSError:
        return False


def _is_recovery_of(p: Path, done: Scan) -> bool:
    """``done`` is what recovering ``p`` produces (a crash inside a previous recovery)."""
    try:
        s = scan(p, allow_truncated=True)
    except LogReadError:
        return False
    status = done.metadata_named(META_STATUS)
    if not status or status[-1].get("status") != STATUS_RECOVERED:
        return False
    if s.metadata_named(META_EPISODE)[:1] != done.metadata_named(META_EPISODE)[:1]:
        return False
    kept, _ = _kept(s)
    theirs, _ = _kept(done)
    return kept == theirs

