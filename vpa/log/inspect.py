"""What is in an MCAP file or a dataset folder: the projection behind ``vpa info``.

Works on *any* MCAP file (profile, library, schemas, channels, counts, time span, attachments,
metadata, chunking) and adds the episode facts when the file is a vpa episode. A folder is
summarised episode by episode with totals by stream and domain; ``.partial`` files are listed
apart and never counted as data. Nothing here raises anything but :class:`LogReadError` (single
files) or :class:`DatasetError` (a folder with nothing to describe); a folder's bad files are
reported, not raised.
"""

from __future__ import annotations

import struct
from collections import Counter
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from vpa.constants import (
    EPISODE_SUFFIX,
    META_EPISODE,
    META_STATUS,
    PARTIAL_SUFFIX,
    STATUS_INCOMPLETE,
    STATUS_RECOVERED,
    TOPIC_IMAGE,
)
from vpa.errors import DatasetError, LogReadError
from vpa.log.checks import episode_problems
from vpa.log.metadata import EpisodeFacts
from vpa.log.scan import MAGIC, CrcError, Scan, scan

LFS_POINTER = b"version https://git-lfs.github.com/spec/"
STATUS_PARTIAL = "partial"  # shown for a .partial file: an unfinished recording, not data

# MCAP opcodes the layout walk looks at
_OP_FOOTER, _OP_CHUNK, _OP_MESSAGE_INDEX, _OP_STATISTICS, _OP_DATA_END = 2, 6, 7, 11, 15


@dataclass(frozen=True)
class SchemaInfo:
    """One schema record."""

    id: int
    name: str
    encoding: str
    size_bytes: int


@dataclass(frozen=True)
class ChannelInfo:
    """One channel with the type and count of its messages."""

    id: int
    topic: str
    message_encoding: str
    message_type: str  # schema name ('' for a schemaless channel)
    messages: int


@dataclass(frozen=True)
class AttachmentInfo:
    """One attachment (its bytes are not kept)."""

    name: str
    media_type: str
    size_bytes: int


@dataclass(frozen=True)
class EpisodeInfo:
    """The vpa facts of an episode file."""

    id: str
    stream: str
    domain: str
    source: str
    status: str  # complete / recovered / incomplete / partial
    steps: int  # from the status record, else highest step + 1
    frames: int  # messages on /observation/image
    sync: dict[str, Any] = field(default_factory=dict)  # a converted episode's sync report


@dataclass(frozen=True)
class Layout:
    """How the file is laid out, from a walk over its top-level records."""

    chunks: int = 0
    compression: tuple[str, ...] = ()  # chunk compressions in use ('none' for uncompressed)
    message_indexes: bool = False
    summary: bool = False  # records after DataEnd (repeated schemas, statistics, indexes...)
    statistics: bool = False


@dataclass(frozen=True)
class FileInfo:
    """Everything ``vpa info FILE`` reports.

    Attributes:
        complete: the scan reached the footer; False for a cut-short file or a ``.partial``.
        stop_reason: why the scan stopped early ('' when complete).
        episode: the vpa facts, or None for a foreign MCAP file.
        episode_error: why the ``vpa.episode`` record could not be read ('' when fine).
    """

    path: str
    size_bytes: int
    partial: bool
    complete: bool
    stop_reason: str
    profile: str
    library: str
    layout: Layout
    message_count: int
    start_ns: int | None
    end_ns: int | None
    schemas: tuple[SchemaInfo, ...]
    channels: tuple[ChannelInfo, ...]
    attachments: tuple[AttachmentInfo, ...]
    metadata: tuple[str, ...]
    episode: EpisodeInfo | None = None
    episode_error: str = ""

    @property
    def duration_s(self) -> float:
        """Span of the message log times, in seconds (0 without messages)."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (counts spelled out for scripts)."""
        out = asdict(self)
        if out["episode"] is not None and not out["episode"]["sync"]:
            del out["episode"]["sync"]  # only converted episodes have a sync report
        out.update(duration_s=self.duration_s, schema_count=len(self.schemas),
                   channel_count=len(self.channels), attachment_count=len(self.attachments),
                   metadata_count=len(self.metadata), chunked=self.layout.chunks > 0,
                   is_episode=self.episode is not None)
        return out


@dataclass(frozen=True)
class BadFile:
    """A file of a folder that could not be described, with the reason."""

    path: str
    error: str


@dataclass(frozen=True)
class PartialInfo:
    """A ``.partial`` of a folder: what ``vpa recover`` could keep from it."""

    path: str
    size_bytes: int
    recoverable: bool
    messages: int
    steps: int
    error: str = ""


@dataclass(frozen=True)
class Totals:
    """Totals over a group of episodes."""

    episodes: int = 0
    steps: int = 0
    frames: int = 0
    messages: int = 0
    size_bytes: int = 0

    def plus(self, info: FileInfo) -> Totals:
        ep = info.episode
        return Totals(self.episodes + 1, self.steps + (ep.steps if ep else 0),
                      self.frames + (ep.frames if ep else 0),
                      self.messages + info.message_count, self.size_bytes + info.size_bytes)


@dataclass(frozen=True)
class FolderInfo:
    """Everything ``vpa info DIR`` reports; only good episode files count in the totals."""

    folder: str
    episodes: tuple[FileInfo, ...]
    partials: tuple[PartialInfo, ...]
    bad: tuple[BadFile, ...]
    totals: Totals = field(default_factory=Totals)
    by_stream: dict[str, Totals] = field(default_factory=dict)
    by_domain: dict[str, Totals] = field(default_factory=dict)

    @property
    def recovered(self) -> tuple[FileInfo, ...]:
        """Episodes that ``vpa recover`` rebuilt from a partial (data, but worth knowing)."""
        return tuple(e for e in self.episodes
                     if e.episode is not None and e.episode.status == STATUS_RECOVERED)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict: one row per episode, totals, recovered, partials, bad files."""
        return {
            "folder": self.folder,
            "episodes": [_row(e) for e in self.episodes],
            "totals": asdict(self.totals),
            "by_stream": {k: asdict(v) for k, v in self.by_stream.items()},
            "by_domain": {k: asdict(v) for k, v in self.by_domain.items()},
            "recovered": [e.path for e in self.recovered],
            "partials": [asdict(p) for p in self.partials],
            "bad": [asdict(b) for b in self.bad],
        }


# --- single files -----------------------------------------------------------------------------


def inspect_file(path: str | Path) -> FileInfo:
    """Describe one MCAP file (an episode, a ``.partial`` or any foreign MCAP).

    Raises:
        LogReadError: missing, unreadable, empty, a Git LFS pointer, not MCAP, or (for a file
            that is not a ``.partial``) cut short or corrupt.
    """
    p = Path(path)
    if p.is_dir():
        raise LogReadError(f"{p}: is a folder; `vpa info` describes a folder with inspect_folder")
    if p.exists() and not p.is_file():  # reading a FIFO or device would block or never end
        raise LogReadError(f"{p}: not a regular file (a FIFO, socket or device); give an "
                           ".mcap file or a dataset folder")
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise LogReadError(f"{p}: no such file") from None
    except OSError as exc:
        raise LogReadError(f"{p}: cannot read ({exc.strerror or exc})") from exc
    _check_bytes(p, data)
    s = scan(p, allow_truncated=True)
    is_partial = p.name.endswith(PARTIAL_SUFFIX)
    if s.error.startswith(CrcError.__name__):
        raise LogReadError(f"{p}: {s.error.split(': ', 1)[1]}; the file is corrupt: restore "
                           "it from a copy")
    if not s.complete and not is_partial:
        raise LogReadError(
            f"{p}: MCAP file cut short or corrupt after {len(s.messages)} complete messages "
            f"({s.error}); if it is a crashed recording, rename it to {p.name}.partial and run "
            f"`vpa recover {p}.partial`")
    episode, episode_error = _episode(p, s, is_partial)
    counts = Counter(m.channel_id for m in s.messages)
    times = [m.log_time for m in s.messages]
    return FileInfo(
        path=str(p), size_bytes=len(data), partial=is_partial, complete=s.complete,
        stop_reason=s.error,
        profile=s.header.profile if s.header else "", library=s.header.library if s.header else "",
        layout=_layout(data), message_count=len(s.messages),
        start_ns=min(times) if times else None, end_ns=max(times) if times else None,
        schemas=tuple(SchemaInfo(x.id, x.name, x.encoding, len(x.data))
                      for _, x in sorted(s.schemas.items())),
        channels=tuple(
            ChannelInfo(c.id, c.topic, c.message_encoding,
                        s.schemas[c.schema_id].name if c.schema_id in s.schemas else "",
                        counts.get(c.id, 0))
            for _, c in sorted(s.channels.items())),
        attachments=tuple(AttachmentInfo(a.name, a.media_type, len(a.data))
                          for a in s.attachments),
        metadata=tuple(m.name for m in s.metadata),
        episode=episode, episode_error=episode_error)


def _check_bytes(p: Path, data: bytes) -> None:
    """Name the usual reasons a file is not MCAP, one line each."""
    if not data:
        raise LogReadError(f"{p}: empty file (0 bytes), not MCAP")
    if data.startswith(LFS_POINTER):
        fields = dict(line.split(" ", 1) for line in data.decode("ascii", "replace").splitlines()
                      if " " in line)
        raise LogReadError(
            f"{p}: a Git LFS pointer file ({fields.get('oid', 'no oid')}, "
            f"{fields.get('size', '?')} bytes in LFS), not MCAP data; fetch the content with "
            "`git lfs pull`")
    if len(data) < len(MAGIC) and MAGIC.startswith(data):
        raise LogReadError(f"{p}: cut short inside the MCAP magic ({len(data)} bytes); no records")
    if not data.startswith(MAGIC):
        raise LogReadError(f"{p}: not an MCAP file (starts with {data[:8]!r}); expected the "
                           "MCAP magic")


def _episode(p: Path, s: Scan, is_partial: bool) -> tuple[EpisodeInfo | None, str]:
    records = s.metadata_named(META_EPISODE)
    if not records:
        return None, ""
    try:
        facts = EpisodeFacts.from_record(records[0], where=str(p))
    except LogReadError as exc:
        return None, str(exc)
    problems = episode_problems(p, s, facts, finished=not is_partial and s.complete)
    status_records = s.metadata_named(META_STATUS)
    last = status_records[-1] if status_records else {}
    status = STATUS_PARTIAL if is_partial else last.get("status", STATUS_INCOMPLETE)
    try:
        steps = int(last["steps"])
    except (KeyError, ValueError):
        steps = max((m.sequence for m in s.messages), default=-1) + 1
    image_ids = {c.id for c in s.channels.values() if c.topic == TOPIC_IMAGE}
    frames = sum(1 for m in s.messages if m.channel_id in image_ids)
    sync = facts.extra.get("sync") if isinstance(facts.extra, dict) else None
    return EpisodeInfo(facts.episode_id, facts.stream, facts.domain, facts.source, status,
                       steps, frames, dict(sync) if isinstance(sync, dict) else {}), (
                           f"{p}: " + "; ".join(problems) if problems else "")


def _layout(data: bytes) -> Layout:
    """Walk the top-level records (headers only); stops quietly where the file is cut."""
    pos = len(MAGIC)
    chunks = 0
    compression: Counter[str] = Counter()
    message_indexes = summary = statistics = data_end = False
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        body = pos + 9
        if body + length > len(data):
            break
        if opcode == _OP_CHUNK and length >= 32:
            (n,) = struct.unpack_from("<I", data, body + 28)
            compression[data[body + 32 : body + 32 + n].decode("utf-8", "replace") or "none"] += 1
            chunks += 1
        elif opcode == _OP_MESSAGE_INDEX:
            message_indexes = True
        elif opcode == _OP_DATA_END:
            data_end = True
        elif opcode == _OP_FOOTER:
            break
        elif data_end:
            summary = True
            statistics = statistics or opcode == _OP_STATISTICS
        pos = body + length
    return Layout(chunks, tuple(sorted(compression)), message_indexes, summary, statistics)


# --- folders ----------------------------------------------------------------------------------


def inspect_folder(folder: str | Path) -> FolderInfo:
    """Describe every episode and partial of a dataset folder (not recursive).

    Raises:
        DatasetError: not a folder, or it holds no ``.mcap`` and no ``.partial`` file.
    """
    root = Path(folder)
    if not root.is_dir():
        raise DatasetError(f"{root}: not a folder")
    names = sorted(q for q in root.iterdir() if q.is_file())
    episode_files = [q for q in names if q.name.endswith(EPISODE_SUFFIX)]
    partial_files = [q for q in names if q.name.endswith(PARTIAL_SUFFIX)]
    if not episode_files and not partial_files:
        raise DatasetError(f"{root}: no episodes here (no {EPISODE_SUFFIX} or {PARTIAL_SUFFIX} "
                           "files); is it the dataset folder?")
    episodes: list[FileInfo] = []
    bad: list[BadFile] = []
    totals = Totals()
    by_stream: dict[str, Totals] = {}
    by_domain: dict[str, Totals] = {}
    for q in episode_files:
        try:
            info = inspect_file(q)
        except LogReadError as exc:
            bad.append(BadFile(str(q), _strip(exc, q)))
            continue
        if info.episode is None:
            why = info.episode_error or f"no {META_EPISODE} metadata; not a vpa episode"
            bad.append(BadFile(str(q), _strip(why, q)))
            continue
        episodes.append(info)
        ep = info.episode
        totals = totals.plus(info)
        by_stream[ep.stream] = by_stream.get(ep.stream, Totals()).plus(info)
        by_domain[ep.domain] = by_domain.get(ep.domain, Totals()).plus(info)
    partials = tuple(_partial(q) for q in partial_files)
    return FolderInfo(str(root), tuple(episodes), partials, tuple(bad), totals,
                      dict(sorted(by_stream.items())), dict(sorted(by_domain.items())))


def _partial(q: Path) -> PartialInfo:
    try:
        info = inspect_file(q)
    except LogReadError as exc:
        return PartialInfo(str(q), _size(q), False, 0, 0, _strip(exc, q))
    if info.episode is None:
        why = info.episode_error or (f"no {META_EPISODE} record: the recording died before its "
                                     "header; nothing to recover")
        return PartialInfo(str(q), info.size_bytes, False, info.message_count, 0, _strip(why, q))
    return PartialInfo(str(q), info.size_bytes, True, info.message_count, info.episode.steps)


def _size(q: Path) -> int:
    try:
        return q.stat().st_size
    except OSError:
        return 0


def _strip(error: object, q: Path) -> str:
    """The error text without the leading ``<path>: `` (the row already names the file)."""
    text = str(error)
    prefix = f"{q}: "
    return text[len(prefix):] if text.startswith(prefix) else text


def _row(e: FileInfo) -> dict[str, Any]:
    ep = e.episode
    if ep is None:  # only episodes become rows; keep the path of anything else
        return {"path": e.path}
    return {"path": e.path, "id": ep.id, "stream": ep.stream, "domain": ep.domain,
            "source": ep.source, "status": ep.status, "steps": ep.steps, "frames": ep.frames,
            "messages": e.message_count, "size_bytes": e.size_bytes,
            "duration_s": e.duration_s, "start_ns": e.start_ns, "end_ns": e.end_ns}


# --- text -------------------------------------------------------------------------------------


def human_bytes(n: int) -> str:
    """``1234567`` → ``1.2 MB``."""
    size = float(n)
    for unit in ("B", "kB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    return f"{n} B"


def _time(ns: int | None) -> str:
    if ns is None:
        return "-"
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def table(headers: tuple[str, ...], rows: list[tuple[Any, ...]], indent: str = "  ") -> str:
    """A plain fixed-width table; numbers right-aligned."""
    cells = [[str(c) for c in r] for r in rows]
    widths = [max([len(h)] + [len(r[i]) for r in cells]) for i, h in enumerate(headers)]
    numeric = [all(isinstance(r[i], int | float) for r in rows) and bool(rows)
               for i in range(len(headers))]

    def line(values: list[str]) -> str:
        parts = [v.rjust(w) if num else v.ljust(w) for v, w, num in zip(values, widths, numeric,
                                                                          strict=True)]
        return (indent + "  ".join(parts)).rstrip()

    return "\n".join([line(list(headers))] + [line(r) for r in cells])


def format_sync(sync: dict[str, Any]) -> str:
    """A converted episode's sync report in a line: actions matched to frames, dropped, the
    largest age of a matched action and the limit."""
    if "matched" not in sync:
        return f"{sync.get('frames', '?')} frames, no actions"
    return (f"{sync['matched']} action(s) matched to {sync.get('frames', '?')} frames, "
            f"{sync.get('dropped', 0)} dropped, max age {sync.get('max_skew_ns', 0) / 1e6:.1f} ms "
            f"(limit {sync.get('max_age_ns', 0) / 1e6:.1f} ms, {sync.get('lookup', '?')})")


def format_file(info: FileInfo) -> str:
    """The readable report of one file."""
    lay = info.layout
    chunking = (f"chunked: {lay.chunks} chunk{'s' if lay.chunks != 1 else ''} "
                f"({', '.join(lay.compression)})" if lay.chunks else "not chunked")
    state = "complete" if info.complete else f"incomplete: {info.stop_reason}"
    lines = [
        f"file        {info.path}",
        f"size        {human_bytes(info.size_bytes)} ({info.size_bytes} bytes), {state}",
        f"mcap        profile {info.profile or '-'!s}, library {info.library or '-'!s}, "
        f"{chunking}, summary {'yes' if lay.summary else 'no'}, "
        f"statistics {'yes' if lay.statistics else 'no'}",
        f"messages    {info.message_count} over {info.duration_s:.3f} s "
        f"({_time(info.start_ns)} .. {_time(info.end_ns)})",
    ]
    ep = info.episode
    if ep is not None:
        lines.append(f"episode     {ep.id}: stream {ep.stream}, domain {ep.domain}, source "
                     f"{ep.source}, status {ep.status}, {ep.steps} steps ({ep.frames} frames)")
        if ep.sync:
            lines.append(f"sync        {format_sync(ep.sync)}")
        if info.partial:
            lines.append(f"            an unfinished recording, not data: run `vpa recover "
                         f"{info.path}`")
    elif info.episode_error:
        lines.append(f"episode     unreadable: {info.episode_error}")
    else:
        lines.append("episode     not a vpa episode (no vpa.episode metadata)")
    lines.append(f"schemas ({len(info.schemas)})")
    if info.schemas:
        lines.append(table(("id", "name", "encoding", "bytes"),
                           [(s.id, s.name, s.encoding, s.size_bytes) for s in info.schemas]))
    lines.append(f"channels ({len(info.channels)})")
    if info.channels:
        lines.append(table(("id", "topic", "type", "encoding", "messages"),
                           [(c.id, c.topic, c.message_type or "-", c.message_encoding,
                             c.messages) for c in info.channels]))
    lines.append(f"attachments ({len(info.attachments)})")
    if info.attachments:
        lines.append(table(("name", "media type", "bytes"),
                           [(a.name, a.media_type, a.size_bytes) for a in info.attachments]))
    names = ", ".join(info.metadata) if info.metadata else "-"
    lines.append(f"metadata ({len(info.metadata)}) {names}")
    return "\n".join(lines)


def format_folder(info: FolderInfo) -> str:
    """The readable report of a dataset folder."""
    t = info.totals
    lines = [f"dataset {info.folder}: {t.episodes} episodes, {t.steps} steps, {t.messages} "
             f"messages, {human_bytes(t.size_bytes)}"]
    if info.episodes:
        lines.append(table(
            ("file", "stream", "domain", "status", "steps", "messages", "size", "seconds"),
            [(Path(e.path).name, e.episode.stream, e.episode.domain, e.episode.status,
              e.episode.steps, e.message_count, human_bytes(e.size_bytes),
              round(e.duration_s, 3)) for e in info.episodes if e.episode is not None]))
    for title, groups in (("stream", info.by_stream), ("domain", info.by_domain)):
        if groups:
            lines.append(f"by {title}")
            lines.append(table((title, "episodes", "steps", "messages", "size"),
                               [(k, v.episodes, v.steps, v.messages, human_bytes(v.size_bytes))
                                for k, v in groups.items()]))
    if info.recovered:
        lines.append(f"recovered ({len(info.recovered)}, rebuilt from partials; counted above)")
        lines.extend(f"  {Path(e.path).name}" for e in info.recovered)
    if info.partials:
        lines.append(f"partials ({len(info.partials)}, unfinished recordings, not data; "
                     f"`vpa recover {info.folder}`)")
        lines.append(table(("file", "size", "recoverable", "messages", "steps", "problem"),
                           [(Path(p.path).name, human_bytes(p.size_bytes),
                             "yes" if p.recoverable else "no", p.messages, p.steps,
                             p.error or "-") for p in info.partials]))
    if info.bad:
        lines.append(f"bad files ({len(info.bad)}, not counted)")
        lines.extend(f"  {Path(b.path).name}: {b.error}" for b in info.bad)
    return "\n".join(lines)
