"""The dataset index: ``DATASET/index/``, a rebuildable projection of the episode files.

    report = build_index("datasets/rope")            # vpa.data.build; `vpa build datasets/rope`
    index = DatasetIndex.open("datasets/rope")       # refuses a missing or stale index
    index.frames[index.frame_rows(episode=3)]         # (L, 64, 64, C) uint8, from the cache

Files (written to temporary names and renamed; ``provenance.json`` is removed first and
written last, so a crash can never leave an index that looks valid but is not):

- ``episodes.parquet``: one row per episode file, in file-name order. ``episode`` (int32),
  ``episode_id``, ``file``, ``sha256``, ``size_bytes``, ``mtime_ns`` (change detection),
  ``stream``, ``domain``, ``source``, ``status``, ``length`` (frames), ``frame_offset`` (first
  row in ``frames.npy``), ``context_row`` (row in ``context.npy``, -1: none), ``split``
  (``train``/``val``), ``action_names``, ``state_names``.
- ``transitions.parquet``: one row per frame. ``episode``, ``step``, ``frame`` (row in
  ``frames.npy``), ``next_frame`` (the row of step + 1, -1 when there is none), ``stream``,
  ``has_action``, then ``action_<name>`` and ``state_<name>`` columns (float64, null where the
  step has none; the action at step t leads from frame t to t + 1).
- ``frames.npy``: every frame, (N, H, W, C) uint8, episode after episode (np.load(...,
  mmap_mode="r")). ``context.npy``: (K, H, W, C) uint8 context images.
- ``stats.json``: mean/std/min/max/count of every action and state column (normalisation).
- ``splits.json``: train/val episode ids, per stream, deterministic from ``seed``.
- ``provenance.json``: ``index_sha256`` (over the episodes' file hashes, in order — what a
  training run records), counts, the build config, the sha256/size of every index file, and
  ``refused``: the episode files left out (malformed, or without frames), with size, mtime
  and the reason.

Incremental: an episode whose size and mtime are unchanged is not read; one whose size or mtime
changed is hashed, and re-read only when its sha256 changed. Unchanged frames are copied from
the previous cache. Deleting ``index/`` and rebuilding gives byte-identical files.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vpa.constants import INDEX_DIR, STREAMS
from vpa.errors import DatasetError
from vpa.log.dataset import list_episodes

INDEX_FORMAT = "vpa-index-1"
EPISODES_FILE = "episodes.parquet"
TRANSITIONS_FILE = "transitions.parquet"
FRAMES_FILE = "frames.npy"
CONTEXT_FILE = "context.npy"
STATS_FILE = "stats.json"
SPLITS_FILE = "splits.json"
PROVENANCE_FILE = "provenance.json"
INDEX_FILES = (EPISODES_FILE, TRANSITIONS_FILE, FRAMES_FILE, CONTEXT_FILE, STATS_FILE,
               SPLITS_FILE)
SPLITS = ("train", "val")


def column_name(prefix: str, name: str) -> str:
    """``action`` + ``linear.x`` → ``action_linear_x`` (a plain column name)."""
    clean = re.sub(r"[^0-9A-Za-z_]+", "_", name).strip("_") or "value"
    return f"{prefix}_{clean}"


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file's content."""
    with path.open("rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def index_sha256(files: Sequence[str], sha256s: Sequence[str]) -> str:
    """The index hash: over ``file sha256`` lines in file order."""
    h = hashlib.sha256(INDEX_FORMAT.encode() + b"\n")
    for name, digest in zip(files, sha256s, strict=True):
        h.update(f"{name} {digest}\n".encode())
    return h.hexdigest()


# --- the index, read side ------------------------------------------------------------------------

class DatasetIndex:
    """An opened, validated index of a dataset folder.

    Attributes:
        folder: the dataset folder.
        episodes: the episodes table.
        transitions: the transitions table.
        frames: (N, H, W, C) uint8, memory-mapped.
        context: (K, H, W, C) uint8, memory-mapped.
        stats / splits / provenance: the JSON files.

    Use :meth:`open`.
    """

    def __init__(self, folder: Path, episodes: pa.Table, transitions: pa.Table,
                 stats: dict[str, Any], splits: dict[str, Any],
                 provenance: dict[str, Any]) -> None:
        self.folder = folder
        self.dir = folder / INDEX_DIR
        self.episodes = episodes
        self.transitions = transitions
        self.stats = stats
        self.splits = splits
        self.provenance = provenance
        self._frames: np.ndarray | None = None
        self._context: np.ndarray | None = None

    @classmethod
    def open(cls, folder: str | Path, *, check_fresh: bool = True,
             verify: bool = False) -> DatasetIndex:
        """Open the index of ``folder``.

        Args:
            folder: the dataset folder.
            check_fresh: refuse an index that does not match the episode files (new, changed
                or removed files, by size and mtime).
            verify: also check the sha256 of every index file (reads them all).

        Raises:
            DatasetError: no index, an incomplete or corrupt one, or a stale one; the message
                says to run ``vpa build``.
        """
        f = Path(folder)
        d = f / INDEX_DIR
        fix = f"run `vpa build {f}`"
        prov_path = d / PROVENANCE_FILE
        if not prov_path.is_file():
            what = "has no index" if not d.exists() else "has no complete index"
            raise DatasetError(f"{f}: the dataset {what} ({prov_path} missing); {fix}")
        try:
            prov = json.loads(prov_path.read_text())
            if prov.get("format") != INDEX_FORMAT:
                raise DatasetError(f"{f}: index format {prov.get('format')!r} is not "
                                   f"{INDEX_FORMAT!r}; {fix}")
            for name, rec in prov["files"].items():
                p = d / name
                if not p.is_file() or p.stat().st_size != rec["size"]:
                    raise DatasetError(f"{f}: index file {name} is missing or has another "
                                       f"size than recorded; {fix}")
                if verify and file_sha256(p) != rec["sha256"]:
                    raise DatasetError(f"{f}: index file {name} does not match its recorded "
                                       f"sha256; {fix}")
            episodes = pq.read_table(d / EPISODES_FILE)
            transitions = pq.read_table(d / TRANSITIONS_FILE)
            stats = json.loads((d / STATS_FILE).read_text())
            splits = json.loads((d / SPLITS_FILE).read_text())
        except (OSError, ValueError, KeyError, TypeError, pa.ArrowException) as exc:
            raise DatasetError(f"{f}: the index is unreadable ({exc}); {fix}") from exc
        index = cls(f, episodes, transitions, stats, splits, prov)
        if check_fresh:
            problem = index.staleness()
            if problem:
                raise DatasetError(f"{f}: the index is stale ({problem}); {fix}")
        return index

    def staleness(self) -> str:
        """Why the index no longer matches the episode files ('' when it does)."""
        known = dict(zip(self.episodes.column("file").to_pylist(),
                         zip(self.episodes.column("size_bytes").to_pylist(),
                             self.episodes.column("mtime_ns").to_pylist(), strict=True),
                         strict=True))
        # a file refused by the build, still as it was then, is not news
        for rec in self.provenance.get("refused", []):
            known.setdefault(rec["file"], (rec["size_bytes"], rec["mtime_ns"]))
        now = {p.name: p for p in list_episodes(self.folder)}
        new = sorted(set(now) - set(known))
        removed = sorted(set(known) - set(now))
        changed = []
        for name in sorted(set(now) & set(known)):
            st = now[name].stat()
            if (st.st_size, st.st_mtime_ns) != known[name]:
                changed.append(name)
        parts = [f"{len(v)} {k} episode file(s), e.g. {v[0]}"
                 for k, v in (("new", new), ("changed", changed), ("removed", removed)) if v]
        return "; ".join(parts)

    # --- views -------------------------------------------------------------------------------
    @property
    def frames(self) -> np.ndarray:
        """(N, H, W, C) uint8, memory-mapped (read-only)."""
        if self._frames is None:
            self._frames = np.load(self.dir / FRAMES_FILE, mmap_mode="r")
        return self._frames

    @property
    def context(self) -> np.ndarray:
        """(K, H, W, C) uint8 context images, memory-mapped (read-only)."""
        if self._context is None:
            self._context = np.load(self.dir / CONTEXT_FILE, mmap_mode="r")
        return self._context

    @property
    def frames_path(self) -> Path:
        """The frame cache file."""
        return self.dir / FRAMES_FILE

    @property
    def context_path(self) -> Path:
        """The context cache file."""
        return self.dir / CONTEXT_FILE

    @property
    def index_sha256(self) -> str:
        """The index hash (record it with every artifact trained from this index)."""
        return str(self.provenance["index_sha256"])

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """(H, W, C) of every frame."""
        h, w, c = self.provenance["image_shape"]
        return int(h), int(w), int(c)

    @property
    def num_episodes(self) -> int:
        """Episodes in the index."""
        return self.episodes.num_rows

    @property
    def action_columns(self) -> list[str]:
        """``action_*`` columns of the transitions table."""
        return [n for n in self.transitions.column_names if n.startswith("action_")]

    @property
    def state_columns(self) -> list[str]:
        """``state_*`` columns of the transitions table."""
        return [n for n in self.transitions.column_names if n.startswith("state_")]

    def column(self, name: str, table: str = "transitions") -> np.ndarray:
        """A column as numpy (nulls → NaN for floats)."""
        t = self.transitions if table == "transitions" else self.episodes
        col = t.column(name)
        if pa.types.is_floating(col.type):
            return col.to_numpy(zero_copy_only=False)  # nulls become NaN
        return np.asarray(col.to_numpy(zero_copy_only=False))

    def episode_mask(self, split: str | None = None,
                     streams: Sequence[str] | None = None) -> np.ndarray:
        """(E,) bool: episodes in ``split`` (None: all) and in ``streams`` (None: all).

        Raises:
            DatasetError: an unknown split or stream name.
        """
        if split is not None and split not in SPLITS:
            raise DatasetError(f"split {split!r} is not one of {SPLITS} (or None for all)")
        bad = [s for s in streams or () if s not in STREAMS]
        if bad:
            raise DatasetError(f"streams {bad} are not among {STREAMS}")
        mask = np.ones(self.num_episodes, dtype=bool)
        if split is not None:
            mask &= self.column("split", "episodes") == split
        if streams is not None:
            mask &= np.isin(self.column("stream", "episodes"), list(streams))
        return mask

    def stream_counts(self, mask: np.ndarray | None = None) -> dict[str, int]:
        """Episodes per stream (of the masked episodes)."""
        s = self.column("stream", "episodes")
        if mask is not None:
            s = s[mask]
        names, counts = np.unique(s, return_counts=True)
        return {str(n): int(c) for n, c in zip(names, counts, strict=True)}

    def frame_rows(self, episode: int) -> np.ndarray:
        """Rows of ``frames`` holding one episode (by its ``episode`` number)."""
        off = int(self.column("frame_offset", "episodes")[episode])
        n = int(self.column("length", "episodes")[episode])
        return np.arange(off, off + n, dtype=np.int64)
