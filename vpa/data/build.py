"""Building the dataset index (``vpa build``): the write side of :mod:`vpa.data.index`.

    report = build_index("datasets/rope", config=BuildConfig(seed=0, val_fraction=0.1))

Incremental: an episode whose size and mtime are unchanged is not read; one whose size or mtime
changed is hashed, and re-read only when its sha256 changed. Unchanged frames are copied from
the previous cache. Every file is written under a temporary name and renamed;
``provenance.json`` is removed first and written last, so a crash never leaves an index that
looks valid but is not. Deleting ``index/`` and rebuilding gives byte-identical files.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vpa import __version__
from vpa.constants import INDEX_DIR
from vpa.data.config import BuildConfig
from vpa.data.frames import EpisodeArrays, read_episode
from vpa.data.index import (
    CONTEXT_FILE,
    EPISODES_FILE,
    FRAMES_FILE,
    INDEX_FORMAT,
    PROVENANCE_FILE,
    SPLITS_FILE,
    STATS_FILE,
    TRANSITIONS_FILE,
    column_name,
    file_sha256,
    index_sha256,
)
from vpa.errors import DatasetError
from vpa.log.container import fsync_dir
from vpa.log.dataset import list_episodes

Progress = Callable[[int], None]


@dataclass
class BuildReport:
    """What ``build_index`` did.

    Attributes:
        folder: the dataset folder.
        episodes / frames: totals in the index.
        read: episodes decoded this time; reused: taken from the previous index
            (``rehashed``: of those, hashed because size or mtime changed); removed: in the
            previous index, gone now.
        index_sha256: the index hash (see ``provenance.json``).
        streams: episodes per stream.
        seconds: wall time.
        refused: ``(file, reason)`` of every episode file left out of the index because it
            is malformed or holds no frame (also listed in ``provenance.json``).
    """

    folder: str
    episodes: int = 0
    frames: int = 0
    read: int = 0
    reused: int = 0
    rehashed: int = 0
    removed: int = 0
    index_sha256: str = ""
    streams: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    refused: list[tuple[str, str]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)


def _columns(prefix: str, names_per_episode: Sequence[tuple[str, ...]]
             ) -> tuple[list[str], list[dict[str, str]]]:
    """The union of column names (first-seen order) and, per episode, name → column."""
    cols: list[str] = []
    by_name: dict[str, str] = {}
    maps = []
    for names in names_per_episode:
        m = {}
        for n in names:
            if n not in by_name:
                col = column_name(prefix, n)
                if col in cols:
                    other = next(k for k, v in by_name.items() if v == col)
                    raise DatasetError(f"{prefix} names {other!r} and {n!r} both become column "
                                       f"{col!r}; rename one in the recorder or spec")
                by_name[n] = col
                cols.append(col)
            m[n] = by_name[n]
        maps.append(m)
    return cols, maps


# --- atomic file writing -------------------------------------------------------------------------

class _AtomicFile:
    """Write ``path`` under a temporary name, hashing as it goes; ``commit`` renames it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        self.f: BinaryIO = open(self.tmp, "wb")  # noqa: SIM115 - closed in commit/discard
        self.sha = hashlib.sha256()
        self.size = 0

    def write(self, data: bytes | memoryview) -> None:
        self.f.write(data)
        self.sha.update(data)
        self.size += len(data)

    def commit(self) -> dict[str, Any]:
        self.f.flush()
        os.fsync(self.f.fileno())
        self.f.close()
        os.replace(self.tmp, self.path)
        return {"sha256": self.sha.hexdigest(), "size": self.size}

    def discard(self) -> None:
        self.f.close()
        with contextlib.suppress(FileNotFoundError):
            self.tmp.unlink()


def _write_bytes(path: Path, data: bytes) -> dict[str, Any]:
    f = _AtomicFile(path)
    try:
        f.write(data)
    except BaseException:
        f.discard()
        raise
    return f.commit()


def _json_bytes(obj: Any) -> bytes:
    return (json.dumps(obj, indent=1, sort_keys=True, allow_nan=False) + "\n").encode()


def _parquet_bytes(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd", row_group_size=1 << 20)
    return sink.getvalue().to_pybytes()


class _NpyWriter:
    """An (N, H, W, C) uint8 ``.npy`` written frame block by frame block."""

    def __init__(self, path: Path, shape: tuple[int, ...]) -> None:
        self.file = _AtomicFile(path)
        head = io.BytesIO()
        np.lib.format.write_array_header_1_0(
            head, {"descr": "|u1", "fortran_order": False, "shape": tuple(shape)})
        self.file.write(head.getvalue())
        self.expected = int(np.prod(shape))
        self.written = 0

    def write(self, block: np.ndarray) -> None:
        data = np.ascontiguousarray(block, dtype=np.uint8)
        self.file.write(data.reshape(-1).data)
        self.written += data.size

    def commit(self) -> dict[str, Any]:
        if self.written != self.expected:
            self.file.discard()
            raise DatasetError(f"{self.file.path}: wrote {self.written} bytes of "
                               f"{self.expected}; internal error, rebuild with --full")
        return self.file.commit()

    def discard(self) -> None:
        self.file.discard()


@dataclass
class _Entry:
    """One episode while building."""

    file: str
    size_bytes: int
    mtime_ns: int
    sha256: str
    meta: dict[str, Any]  # row of the episodes table (without position-dependent fields)
    old_offset: int = -1  # where its frames are in the previous cache (-1: read anew)
    old_context_row: int = -1
    arrays: EpisodeArrays | None = None


def _previous(d: Path) -> tuple[dict[str, dict[str, Any]], np.ndarray | None,
                                np.ndarray | None, pa.Table | None]:
    """The previous index's episodes by file, its caches and transitions (or nothing)."""
    prov = d / PROVENANCE_FILE
    try:
        info = json.loads(prov.read_text())
        # no "refused" list: built before episodes were validated, so read every file again
        if info.get("format") != INDEX_FORMAT or "refused" not in info:
            return {}, None, None, None
        for name, rec in info["files"].items():
            if (d / name).stat().st_size != rec["size"]:
                return {}, None, None, None
        episodes = pq.read_table(d / EPISODES_FILE).to_pylist()
        transitions = pq.read_table(d / TRANSITIONS_FILE)
        frames = np.load(d / FRAMES_FILE, mmap_mode="r")
        context = np.load(d / CONTEXT_FILE, mmap_mode="r")
    except (OSError, ValueError, KeyError, TypeError, pa.ArrowException):
        return {}, None, None, None
    return {row["file"]: row for row in episodes}, frames, context, transitions


def _meta_of(arrays: EpisodeArrays) -> dict[str, Any]:
    f = arrays.facts
    return {"episode_id": f.episode_id, "stream": f.stream, "domain": f.domain,
            "source": f.source, "status": arrays.status, "length": len(arrays.steps),
            "action_names": list(f.action_names), "state_names": list(f.state_names),
            "image_shape": list(arrays.frames.shape[1:]) or list(f.image_shape),
            "has_context": arrays.context is not None}


def _split(entries: Sequence[_Entry], cfg: BuildConfig) -> list[str]:
    """train/val per episode: within each stream, the val_fraction with the smallest
    sha256(seed, episode_id) — stable as episodes are added."""
    out = ["train"] * len(entries)
    by_stream: dict[str, list[int]] = {}
    for i, e in enumerate(entries):
        by_stream.setdefault(e.meta["stream"], []).append(i)
    for members in by_stream.values():
        n_val = round(cfg.val_fraction * len(members))
        if cfg.val_fraction > 0 and len(members) >= 2:
            n_val = min(max(n_val, 1), len(members) - 1)
        keys = sorted(members, key=lambda i: hashlib.sha256(
            f"{cfg.seed}:{entries[i].meta['episode_id']}".encode()).hexdigest())
        for i in keys[:n_val]:
            out[i] = "val"
    return out


def build_index(folder: str | Path, *, config: BuildConfig | None = None, full: bool = False,
                progress: Progress | None = None) -> BuildReport:
    """Build or update ``folder/index/``.

    Args:
        folder: the dataset folder.
        config: split seed and fraction.
        full: ignore the previous index (read every episode).
        progress: called with 1 per episode handled.

    Returns:
        What was done.

    A malformed episode file (unreadable, inconsistent metadata, an episode id other than its
    file name, so also a copy repeating another file's id) or one without a frame is left out
    and named in ``report.refused`` (and in ``provenance.json``, so that the index is not
    stale because of it); the others are indexed. The caller decides what a refusal means
    (``vpa build`` exits 1).

    Raises:
        DatasetError: the folder is missing, has no episodes, every episode was refused,
            ``index`` is not a folder, or episodes have different image shapes.
    """
    root = Path(folder)
    list_episodes(root)  # refuses a missing folder before it is locked
    with _build_lock(root):
        return _build_locked(root, config or BuildConfig(), full, progress)


@contextlib.contextmanager
def _build_lock(root: Path) -> Iterator[None]:
    """Hold an exclusive lock on the dataset folder while its index is built.

    Two processes that index one folder at once (evaluation workers, a ``vpa build`` next to a
    training run) would otherwise invalidate each other's ``provenance.json`` mid-read; the
    second waits and then finds the index up to date. The lock is on the folder itself, so it
    leaves no file behind and is released when the process dies.
    """
    fd = os.open(root, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _up_to_date(root: Path, cfg: BuildConfig) -> BuildReport | None:
    """The report of the present index when it matches the episode files and ``cfg``, else
    None (then it is built)."""
    from vpa.data.index import DatasetIndex

    try:
        index = DatasetIndex.open(root)
    except DatasetError:
        return None
    prov = index.provenance
    if (prov.get("config") != asdict(cfg) or prov.get("vpa_version") != __version__
            or "refused" not in prov):
        return None
    refused = [(r["file"], r["reason"]) for r in prov["refused"]]
    return BuildReport(folder=str(root), episodes=int(prov["episodes"]),
                       frames=int(prov["frames"]), reused=int(prov["episodes"]),
                       index_sha256=str(prov["index_sha256"]),
                       streams=dict(prov.get("streams", {})), refused=refused)


def _build_locked(root: Path, cfg: BuildConfig, full: bool,
                  progress: Progress | None) -> BuildReport:
    t0 = time.perf_counter()
    if not full:
        same = _up_to_date(root, cfg)
        if same is not None:  # nothing to write: readers of this index are left undisturbed
            if progress is not None:
                progress(same.episodes + len(same.refused))
            same.seconds = time.perf_counter() - t0
            return same
    files = list_episodes(root)
    if not files:
        raise DatasetError(f"{root}: no episode files (*.mcap) to index; record or convert "
                           "some first (`vpa record`, `vpa convert`)")
    d = root / INDEX_DIR
    if (d.exists() or d.is_symlink()) and not d.is_dir():
        raise DatasetError(f"{d} exists and is not a folder; the index lives there: move "
                           "that file aside and build again")
    old, old_frames, old_context, old_transitions = ({}, None, None, None) if full else \
        _previous(d)
    report = BuildReport(folder=str(root))
    report.removed = len(set(old) - {p.name for p in files})

    entries: list[_Entry] = []
    for p in files:
        try:
            st = p.stat()
        except OSError as exc:  # removed while we build
            report.refused.append((p.name, f"cannot stat ({exc.strerror or exc})"))
            continue
        prev = old.get(p.name)
        entry = None
        if prev is not None and old_frames is not None:
            if (prev["size_bytes"], prev["mtime_ns"]) == (st.st_size, st.st_mtime_ns):
                entry = _reuse(p.name, st, prev["sha256"], prev)
            else:
                digest = file_sha256(p)
                if digest == prev["sha256"]:
                    entry = _reuse(p.name, st, digest, prev)
                    report.rehashed += 1
        if entry is None:
            try:
                arrays = read_episode(p)
            except DatasetError as exc:
                report.refused.append((p.name, _reason(p, exc)))
                if progress is not None:
                    progress(1)
                continue
            if not len(arrays.steps):
                report.refused.append((p.name, "holds no frame (/observation/image); an "
                                               "episode without frames is not indexed"))
                if progress is not None:
                    progress(1)
                continue
            entry = _Entry(p.name, st.st_size, st.st_mtime_ns, file_sha256(p), _meta_of(arrays),
                           arrays=arrays)
            report.read += 1
        else:
            report.reused += 1
        entries.append(entry)
        if progress is not None:
            progress(1)
    if not entries:
        first, why = report.refused[0]
        raise DatasetError(f"{root}: every episode file was refused ({len(report.refused)}), "
                           f"e.g. {first}: {why}; nothing was indexed")
    d.mkdir(exist_ok=True)

    shapes: dict[tuple[int, ...], list[str]] = {}
    for e in entries:
        shapes.setdefault(tuple(e.meta["image_shape"]), []).append(e.file)
    if len(shapes) > 1:
        desc = "; ".join(f"{s}: {len(v)} (e.g. {v[0]})" for s, v in shapes.items())
        raise DatasetError(f"{root}: episodes have different image shapes ({desc}); one "
                           "dataset holds one image shape — move the others to their own "
                           "folder")
    image_shape = next(iter(shapes))
    refused = {name: why for name, why in report.refused}
    refused_files = []
    for p in files:
        if p.name in refused:
            with contextlib.suppress(OSError):
                st = p.stat()
                refused_files.append({"file": p.name, "size_bytes": st.st_size,
                                      "mtime_ns": st.st_mtime_ns, "reason": refused[p.name]})
    _write_index(d, entries, image_shape, cfg, old_frames, old_context, old_transitions,
                 report, refused_files)
    report.episodes = len(entries)
    report.seconds = time.perf_counter() - t0
    return report


def _reason(p: Path, exc: DatasetError) -> str:
    """The refusal without the path (the report names the file)."""
    text = str(exc)
    for prefix in (f"{p}: ", f"{p} "):
        if text.startswith(prefix):
            return text[len(prefix):]
    return text


def _reuse(name: str, st: os.stat_result, digest: str, prev: dict[str, Any]) -> _Entry:
    meta = {k: prev[k] for k in ("episode_id", "stream", "domain", "source", "status",
                                 "length", "action_names", "state_names")}
    meta["image_shape"] = list(prev["image_shape"])
    meta["has_context"] = prev["context_row"] >= 0
    return _Entry(name, st.st_size, st.st_mtime_ns, digest, meta,
                  old_offset=prev["frame_offset"], old_context_row=prev["context_row"])


def _old_rows(old_transitions: pa.Table, offset: int, n: int) -> dict[str, np.ndarray]:
    """The previous transitions of one episode (one row per frame, in frame order)."""
    sl = old_transitions.slice(offset, n)
    return {name: sl.column(name).to_numpy(zero_copy_only=False)
            for name in sl.column_names}


def _write_index(d: Path, entries: list[_Entry], image_shape: tuple[int, ...],
                 cfg: BuildConfig, old_frames: np.ndarray | None,
                 old_context: np.ndarray | None, old_transitions: pa.Table | None,
                 report: BuildReport, refused: list[dict[str, Any]]) -> None:
    action_cols, action_maps = _columns("action", [tuple(e.meta["action_names"])
                                                   for e in entries])
    state_cols, state_maps = _columns("state", [tuple(e.meta["state_names"]) for e in entries])
    n_total = sum(int(e.meta["length"]) for e in entries)
    n_context = sum(bool(e.meta["has_context"]) for e in entries)
    splits = _split(entries, cfg)

    # Invalidate first: from here until provenance.json is written again, the index is
    # visibly incomplete.
    prov_path = d / PROVENANCE_FILE
    with contextlib.suppress(FileNotFoundError):
        prov_path.unlink()
    fsync_dir(d)

    frames_w = _NpyWriter(d / FRAMES_FILE, (n_total, *image_shape))
    context_w = _NpyWriter(d / CONTEXT_FILE, (n_context, *image_shape))
    cols: dict[str, list[np.ndarray]] = {k: [] for k in (
        "episode", "step", "frame", "next_frame", "has_action", *action_cols, *state_cols)}
    stream_col: list[str] = []
    ep_rows: list[dict[str, Any]] = []
    offset = 0
    ctx_row = 0
    try:
        for i, e in enumerate(entries):
            n = int(e.meta["length"])
            if e.arrays is not None:
                a = e.arrays
                frames_w.write(a.frames)
                steps = a.steps
                acts = {action_maps[i][nm]: a.actions[:, j]
                        for j, nm in enumerate(e.meta["action_names"])}
                sts = {state_maps[i][nm]: a.states[:, j]
                       for j, nm in enumerate(e.meta["state_names"])}
                if a.context is not None:
                    context_w.write(a.context[None])
            else:
                if old_frames is None or old_transitions is None:
                    raise DatasetError("internal error: a reused episode without a previous "
                                       "index; rebuild with --full")
                frames_w.write(old_frames[e.old_offset : e.old_offset + n])
                prev = _old_rows(old_transitions, e.old_offset, n)
                steps = prev["step"].astype(np.int64)
                acts = {action_maps[i][nm]: prev[column_name("action", nm)]
                        for nm in e.meta["action_names"]}
                sts = {state_maps[i][nm]: prev[column_name("state", nm)]
                       for nm in e.meta["state_names"]}
                if e.old_context_row >= 0 and old_context is not None:
                    context_w.write(old_context[e.old_context_row][None])
            frame = np.arange(offset, offset + n, dtype=np.int64)
            nxt = np.searchsorted(steps, steps + 1)
            has_next = (nxt < n) & (steps[np.minimum(nxt, max(n - 1, 0))] == steps + 1)
            cols["episode"].append(np.full(n, i, dtype=np.int32))
            cols["step"].append(steps.astype(np.int32))
            cols["frame"].append(frame)
            cols["next_frame"].append(np.where(has_next, offset + nxt, -1).astype(np.int64))
            has_action = np.zeros(n, dtype=bool)
            for col in action_cols:
                v = acts.get(col, np.full(n, np.nan))
                cols[col].append(np.asarray(v, dtype=np.float64))
            if acts:
                has_action = np.all(np.isfinite(np.stack([acts[c] for c in acts])), axis=0)
            cols["has_action"].append(has_action)
            for col in state_cols:
                cols[col].append(np.asarray(sts.get(col, np.full(n, np.nan)), dtype=np.float64))
            stream_col += [e.meta["stream"]] * n
            ep_rows.append({
                "episode": i, "episode_id": e.meta["episode_id"], "file": e.file,
                "sha256": e.sha256, "size_bytes": e.size_bytes, "mtime_ns": e.mtime_ns,
                "stream": e.meta["stream"], "domain": e.meta["domain"],
                "source": e.meta["source"], "status": e.meta["status"], "length": n,
                "frame_offset": offset,
                "context_row": ctx_row if e.meta["has_context"] else -1,
                "split": splits[i], "action_names": list(e.meta["action_names"]),
                "state_names": list(e.meta["state_names"]),
                "image_shape": list(e.meta["image_shape"])})
            ctx_row += bool(e.meta["has_context"])
            offset += n
        files = {FRAMES_FILE: frames_w.commit(), CONTEXT_FILE: context_w.commit()}
    except BaseException:
        frames_w.discard()
        context_w.discard()
        raise

    transitions = _transitions_table(cols, stream_col, action_cols, state_cols)
    episodes = pa.Table.from_pylist(ep_rows, schema=_EPISODES_SCHEMA)
    stats = _stats(transitions, action_cols + state_cols)
    split_doc = {"seed": cfg.seed, "val_fraction": cfg.val_fraction,
                 "rule": "per stream, the val_fraction of episodes with the smallest "
                         "sha256(f'{seed}:{episode_id}')",
                 "train": [r["episode_id"] for r in ep_rows if r["split"] == "train"],
                 "val": [r["episode_id"] for r in ep_rows if r["split"] == "val"]}
    files[EPISODES_FILE] = _write_bytes(d / EPISODES_FILE, _parquet_bytes(episodes))
    files[TRANSITIONS_FILE] = _write_bytes(d / TRANSITIONS_FILE, _parquet_bytes(transitions))
    files[STATS_FILE] = _write_bytes(d / STATS_FILE, _json_bytes(stats))
    files[SPLITS_FILE] = _write_bytes(d / SPLITS_FILE, _json_bytes(split_doc))
    streams: dict[str, int] = {}
    for r in ep_rows:
        streams[r["stream"]] = streams.get(r["stream"], 0) + 1
    report.index_sha256 = index_sha256([r["file"] for r in ep_rows],
                                       [r["sha256"] for r in ep_rows])
    report.frames = n_total
    report.streams = dict(sorted(streams.items()))
    provenance = {
        "format": INDEX_FORMAT, "index_sha256": report.index_sha256,
        "vpa_version": __version__, "config": asdict(cfg), "episodes": len(ep_rows),
        "frames": n_total, "context_images": n_context, "image_shape": list(image_shape),
        "streams": report.streams,
        "labelled_transitions": int(np.sum(transitions.column("has_action").to_numpy())),
        "episode_files": [[r["file"], r["sha256"]] for r in ep_rows],
        "refused": refused,
        "files": dict(sorted(files.items()))}
    fsync_dir(d)
    _write_bytes(prov_path, _json_bytes(provenance))
    fsync_dir(d)


_EPISODES_SCHEMA = pa.schema([
    ("episode", pa.int32()), ("episode_id", pa.string()), ("file", pa.string()),
    ("sha256", pa.string()), ("size_bytes", pa.int64()), ("mtime_ns", pa.int64()),
    ("stream", pa.string()), ("domain", pa.string()), ("source", pa.string()),
    ("status", pa.string()), ("length", pa.int32()), ("frame_offset", pa.int64()),
    ("context_row", pa.int32()), ("split", pa.string()),
    ("action_names", pa.list_(pa.string())), ("state_names", pa.list_(pa.string())),
    ("image_shape", pa.list_(pa.int32())),
])


def _cat(parts: list[np.ndarray], dtype: Any) -> np.ndarray:
    return np.concatenate(parts).astype(dtype, copy=False) if parts else np.zeros(0, dtype)


def _transitions_table(cols: dict[str, list[np.ndarray]], stream_col: list[str],
                       action_cols: list[str], state_cols: list[str]) -> pa.Table:
    arrays: dict[str, pa.Array] = {
        "episode": pa.array(_cat(cols["episode"], np.int32)),
        "step": pa.array(_cat(cols["step"], np.int32)),
        "frame": pa.array(_cat(cols["frame"], np.int64)),
        "next_frame": pa.array(_cat(cols["next_frame"], np.int64)),
        "stream": pa.array(stream_col, type=pa.string()).dictionary_encode(),
        "has_action": pa.array(_cat(cols["has_action"], bool)),
    }
    for col in (*action_cols, *state_cols):
        v = _cat(cols[col], np.float64)
        arrays[col] = pa.array(v, mask=~np.isfinite(v))
    return pa.table(arrays)


def _stats(t: pa.Table, columns: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {"columns": {}}
    for col in columns:
        v = t.column(col).to_numpy(zero_copy_only=False)
        v = v[np.isfinite(v)]
        if v.size:
            out["columns"][col] = {"mean": float(v.mean()), "std": float(v.std()),
                                   "min": float(v.min()), "max": float(v.max()),
                                   "count": int(v.size)}
        else:
            out["columns"][col] = {"mean": 0.0, "std": 0.0, "min": 0.0, "max": 0.0,
                                   "count": 0}
    for prefix in ("action", "state"):
        names = [c for c in columns if c.startswith(prefix + "_")]
        out[prefix] = {"columns": names, **{k: [out["columns"][c][k] for c in names]
                                            for k in ("mean", "std", "min", "max", "count")}}
    return out


