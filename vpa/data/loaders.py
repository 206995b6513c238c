"""Torch datasets over the dataset index and its frame cache (no decoding per epoch).

    index = DatasetIndex.open("datasets/rope")                    # refuses a stale index
    pairs = ObservationPairs(index, k=1, split="train")           # (o_t, o_t+k), every stream
    triples = LabelledTriples(index, split="train")               # (o_t, o_t+1, u_t), labelled
    for batch in BatchLoader(triples, batch_size=64, seed=0):     # one sorted gather per batch
        batch["o"], batch["o_next"]    # float32 (B, C, 64, 64) in [-1, 1]
        batch["u"]                     # float32 (B, A)

Every dataset is a map-style ``torch.utils.data.Dataset`` whose items are dicts of tensors;
``get_batch(indices)`` (also ``__getitems__``, which ``torch.utils.data.DataLoader`` uses)
builds a whole batch with one fancy-index of the memory-mapped cache per image key and one
uint8 → float conversion, which is what makes loading fast; :class:`BatchLoader` and
:func:`make_dataloader` feed it sorted index batches. ``as_uint8=True`` keeps images as uint8
(B, H, W, C) so they can be converted on the GPU with :func:`vpa.images.to_tensor`.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from vpa.constants import STREAM_LABELLED
from vpa.data.index import DatasetIndex
from vpa.errors import DatasetError
from vpa.images import to_tensor

Batch = dict[str, torch.Tensor]


def _open_index(index: DatasetIndex | str | Path) -> DatasetIndex:
    return index if isinstance(index, DatasetIndex) else DatasetIndex.open(index)


class _Cache:
    """The memory-mapped caches, opened lazily in each process (a worker reopens them)."""

    def __init__(self, frames: Path, context: Path) -> None:
        self.frames_path, self.context_path = frames, context
        self._frames: np.ndarray | None = None
        self._context: np.ndarray | None = None

    @property
    def frames(self) -> np.ndarray:
        if self._frames is None:
            # a plain ndarray view of the map: fancy-indexing the np.memmap subclass costs
            # a third more per batch (its __array_finalize__ on every result)
            self._frames = np.asarray(np.load(self.frames_path, mmap_mode="r"))
        return self._frames

    @property
    def context(self) -> np.ndarray:
        if self._context is None:
            self._context = np.asarray(np.load(self.context_path, mmap_mode="r"))
        return self._context

    def __getstate__(self) -> dict[str, Any]:
        return {"frames_path": self.frames_path, "context_path": self.context_path}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["frames_path"], state["context_path"])  # type: ignore[misc]


class IndexDataset(Dataset[Batch]):
    """Base of the datasets: rows of frame indices per image key, gathered in batches.

    Subclasses fill ``self.rows`` (key → (M,) int64 rows of the frame cache) and may add
    ``self.vectors`` (key → (M, D) float32) and ``self.ints`` (key → (M,) int64).
    """

    def __init__(self, index: DatasetIndex, *, split: str | None,
                 streams: Sequence[str] | None, with_context: bool, as_uint8: bool) -> None:
        self.index_sha256 = index.index_sha256
        self.folder = index.folder
        self.split = split
        self.as_uint8 = as_uint8
        self.with_context = with_context
        self.image_shape = index.image_shape
        self._cache = _Cache(index.frames_path, index.context_path)
        self.episode_mask = index.episode_mask(split, streams)
        self.rows: dict[str, np.ndarray] = {}
        self.vectors: dict[str, np.ndarray] = {}
        self.ints: dict[str, np.ndarray] = {}
        self._context_row_of_episode = index.column("context_row", "episodes")
        self.rows_context = np.zeros(0, dtype=np.int64)
        self._index: DatasetIndex | None = index  # for messages while building; not pickled

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_index"] = None
        return state

    def _where(self, streams: Sequence[str] | None) -> str:
        parts = [f"split {self.split!r}" if self.split else "all splits"]
        if streams is not None:
            parts.append(f"streams {list(streams)}")
        have = self._index.stream_counts() if self._index is not None else {}
        return f"{self.folder} ({', '.join(parts)}; the index has {have or 'no episodes'})"

    def _add_context(self, episodes: np.ndarray) -> None:
        """Context rows for the items of ``episodes`` (call after the rows are set)."""
        if not self.with_context:
            return
        rows = self._context_row_of_episode[episodes]
        if np.any(rows < 0) and self._index is not None:
            ids = self._index.column("episode_id", "episodes")
            missing = sorted({str(ids[e]) for e in episodes[rows < 0]})
            raise DatasetError(f"{self.folder}: {len(missing)} episode(s) have no context "
                               f"image (/observation/context), e.g. {missing[0]}; load "
                               "without with_context or record context images")
        self.rows_context = rows.astype(np.int64)

    def __len__(self) -> int:
        return len(next(iter(self.rows.values())))

    def __getitem__(self, i: int) -> Batch:
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} items")
        return {k: v[0] for k, v in self.get_batch(np.array([i % len(self)])).items()}

    def __getitems__(self, indices: Sequence[int]) -> Batch:
        return self.get_batch(np.asarray(indices, dtype=np.int64))

    def get_batch(self, indices: np.ndarray) -> Batch:
        """The batch of items ``indices`` (sorted indices read the cache sequentially).

        Returns:
            Image keys: float32 (B, C, H, W) in [-1, 1] (uint8 (B, H, W, C) with
            ``as_uint8``); vector keys float32 (B, D); ``episode``/``step``-like keys int64.
        """
        frames = self._cache.frames
        out: Batch = {}
        for key, rows in self.rows.items():
            out[key] = self._images(frames[rows[indices]])
        if self.with_context:
            out["context"] = self._images(self._cache.context[self.rows_context[indices]])
        for key, vec in self.vectors.items():
            out[key] = torch.from_numpy(vec[indices])
        for key, ints in self.ints.items():
            out[key] = torch.from_numpy(ints[indices])
        return out

    def _images(self, x: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(x) if self.as_uint8 else to_tensor(x)


class ObservationPairs(IndexDataset):
    """Observation pairs (o_t, o_t+k) from one episode, from every stream (by default).

    Args:
        index: an opened index, or a dataset folder.
        k: the step between the two frames.
        split: ``train``, ``val`` or None (all episodes).
        streams: streams to draw from (None: all).
        with_context: add each item's episode context image as ``context``.
        as_uint8: keep images uint8 (B, H, W, C).

    Items: ``o``, ``o_next`` (images), ``context`` (with_context), ``episode``, ``step``.

    Raises:
        DatasetError: no pair exists in the selection, or context images are missing.
    """

    def __init__(self, index: DatasetIndex | str | Path, *, k: int = 1,
                 split: str | None = "train", streams: Sequence[str] | None = None,
                 with_context: bool = False, as_uint8: bool = False) -> None:
        idx = _open_index(index)
        super().__init__(idx, split=split, streams=streams, with_context=with_context,
                         as_uint8=as_uint8)
        if k < 1:
            raise DatasetError(f"k must be >= 1, got {k}")
        ep = idx.column("episode")
        step = idx.column("step").astype(np.int64)
        frame = idx.column("frame")
        keep = self.episode_mask[ep]
        # frames are stored in (episode, step) order: the frame k steps on is found by a
        # search on (episode, step) keys
        key = ep.astype(np.int64) << 32 | step
        target = key + k
        pos = np.searchsorted(key, target)
        ok = keep & (pos < len(key))
        ok[ok] &= key[pos[ok]] == target[ok]
        if not ok.any():
            raise DatasetError(f"no observation pairs {k} step(s) apart in "
                               f"{self._where(streams)}")
        self.k = k
        self.rows = {"o": frame[ok], "o_next": frame[pos[ok]]}
        self.ints = {"episode": ep[ok].astype(np.int64), "step": step[ok]}
        self._add_context(ep[ok])


class LabelledTriples(IndexDataset):
    """Labelled transitions (o_t, o_t+1, u_t) from ``labelled`` episodes only; u_t is the
    action at t, which led from frame t to frame t + 1.

    Args:
        index: an opened index, or a dataset folder.
        split: ``train``, ``val`` or None.
        action_names: action columns to use (``action_*`` names or the bare names); None:
            every action column of the selected episodes (they must all have them).
        normalize: standardise actions with the index's stats (mean/std).
        with_context / as_uint8: as for :class:`ObservationPairs`.

    Items: ``o``, ``o_next``, ``u`` (float32 (A,)), ``context``, ``episode``, ``step``.
    Attributes ``action_columns``, ``action_mean``, ``action_std`` describe ``u``.

    Raises:
        DatasetError: no labelled episodes (or no labelled transitions) in the selection,
            or their actions differ.
    """

    def __init__(self, index: DatasetIndex | str | Path, *, split: str | None = "train",
                 action_names: Sequence[str] | None = None, normalize: bool = False,
                 with_context: bool = False, as_uint8: bool = False) -> None:
        idx = _open_index(index)
        streams = [STREAM_LABELLED]
        super().__init__(idx, split=split, streams=streams, with_context=with_context,
                         as_uint8=as_uint8)
        if not self.episode_mask.any():
            raise DatasetError(f"no labelled episodes in {self._where(streams)}; labelled "
                               "triples need episodes recorded with actions (stream "
                               "'labelled')")
        ep = idx.column("episode")
        nxt = idx.column("next_frame")
        sel = self.episode_mask[ep] & (nxt >= 0)
        cols = self._action_columns(idx, action_names, ep, sel)
        acts = np.stack([idx.column(c) for c in cols], axis=1) if cols else np.zeros(
            (len(ep), 0))
        sel &= np.all(np.isfinite(acts), axis=1)
        if not cols or not sel.any():
            raise DatasetError(f"no labelled transitions (an action at t and a frame at t + 1)"
                               f" in {self._where(streams)}")
        stats = idx.stats.get("columns", {})
        self.action_columns = cols
        self.action_mean = np.array([stats[c]["mean"] for c in cols], dtype=np.float32)
        std = np.array([stats[c]["std"] for c in cols], dtype=np.float32)
        self.action_std = np.where(std > 0, std, 1.0).astype(np.float32)
        u = acts[sel].astype(np.float32)
        if normalize:
            u = (u - self.action_mean) / self.action_std
        self.normalize = normalize
        self.rows = {"o": idx.column("frame")[sel], "o_next": nxt[sel]}
        self.vectors = {"u": np.ascontiguousarray(u)}
        self.ints = {"episode": ep[sel].astype(np.int64),
                     "step": idx.column("step")[sel].astype(np.int64)}
        self._add_context(ep[sel])

    def _action_columns(self, idx: DatasetIndex, names: Sequence[str] | None,
                        ep: np.ndarray, sel: np.ndarray) -> list[str]:
        have = idx.action_columns
        if names is not None:
            cols = [n if n.startswith("action_") else f"action_{n}" for n in names]
            unknown = [c for c in cols if c not in have]
            if unknown:
                raise DatasetError(f"{self.folder}: action columns {unknown} are not in the "
                                   f"index; it has {have}")
            return cols
        per_episode = idx.column("action_names", "episodes")
        chosen = {tuple(per_episode[e]) for e in np.unique(ep[sel])}
        if len(chosen) > 1:
            raise DatasetError(f"{self.folder}: labelled episodes have different actions "
                               f"{sorted(chosen)}; pass action_names=... or split the dataset")
        from vpa.data.index import column_name

        return [column_name("action", n) for n in next(iter(chosen), ())]


class StartGoalPairs(IndexDataset):
    """Start and goal frames from one episode: random (start before goal, at least
    ``min_gap`` steps apart) or given.

    Args:
        index: an opened index, or a dataset folder.
        n: how many random pairs (ignored with ``pairs``).
        seed: seed of the random pairs.
        min_gap: the least number of frames from start to goal.
        pairs: given pairs, ``(episode_id, start_step, goal_step)``.
        split / streams / with_context / as_uint8: as for :class:`ObservationPairs`.

    Items: ``start``, ``goal``, ``context``, ``episode``, ``start_step``, ``goal_step``.

    Raises:
        DatasetError: no episode is long enough, or a given pair names an unknown episode or
            step.
    """

    def __init__(self, index: DatasetIndex | str | Path, *, n: int = 64, seed: int = 0,
                 min_gap: int = 1, pairs: Sequence[tuple[str, int, int]] | None = None,
                 split: str | None = None, streams: Sequence[str] | None = None,
                 with_context: bool = False, as_uint8: bool = False) -> None:
        idx = _open_index(index)
        super().__init__(idx, split=split, streams=streams, with_context=with_context,
                         as_uint8=as_uint8)
        offsets = idx.column("frame_offset", "episodes")
        lengths = idx.column("length", "episodes").astype(np.int64)
        steps = idx.column("step").astype(np.int64)
        if pairs is not None:
            ids = {str(e): i for i, e in enumerate(idx.column("episode_id", "episodes"))}
            eps, a, b = [], [], []
            for eid, s0, s1 in pairs:
                if eid not in ids:
                    raise DatasetError(f"{self.folder}: no episode {eid!r} in the index")
                e = ids[eid]
                seg = steps[offsets[e] : offsets[e] + lengths[e]]
                rows = []
                for s in (s0, s1):
                    hit = np.flatnonzero(seg == s)
                    if not hit.size:
                        raise DatasetError(f"{self.folder}: episode {eid} has no step {s} "
                                           f"(steps {int(seg[0])}..{int(seg[-1])})")
                    rows.append(int(offsets[e] + hit[0]))
                eps.append(e)
                a.append(rows[0])
                b.append(rows[1])
            ep_arr = np.array(eps, dtype=np.int64)
            start, goal = np.array(a, dtype=np.int64), np.array(b, dtype=np.int64)
        else:
            eligible = np.flatnonzero(self.episode_mask & (lengths > min_gap))
            if not eligible.size:
                raise DatasetError(f"no episode with more than {min_gap} frames in "
                                   f"{self._where(streams)}")
            rng = np.random.default_rng(seed)
            ep_arr = eligible[rng.integers(0, eligible.size, size=n)]
            length = lengths[ep_arr]
            lo = (rng.random(n) * (length - min_gap)).astype(np.int64)       # [0, L - gap)
            hi = lo + min_gap + (rng.random(n) * (length - min_gap - lo)).astype(np.int64)
            start, goal = offsets[ep_arr] + lo, offsets[ep_arr] + hi
        self.rows = {"start": start, "goal": goal}
        self.ints = {"episode": ep_arr, "start_step": steps[start], "goal_step": steps[goal]}
        self._add_context(ep_arr)


class SortedBatchSampler(Sampler[list[int]]):
    """Index batches, each sorted (so a batch reads the frame cache front to back).

    Args:
        n: dataset length.
        batch_size: items per batch.
        shuffle: a new permutation every epoch (``seed + epoch``).
        seed: the seed.
        drop_last: drop a last, smaller batch.
    """

    def __init__(self, n: int, batch_size: int, *, shuffle: bool = True, seed: int = 0,
                 drop_last: bool = False) -> None:
        if batch_size < 1:
            raise DatasetError(f"batch_size must be >= 1, got {batch_size}")
        self.n, self.batch_size, self.shuffle = n, batch_size, shuffle
        self.seed, self.drop_last = seed, drop_last
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Choose the permutation of ``epoch``."""
        self.epoch = epoch

    def batches(self) -> Iterator[np.ndarray]:
        """Sorted int64 index arrays."""
        order = (np.random.default_rng([self.seed, self.epoch]).permutation(self.n)
                 if self.shuffle else np.arange(self.n))
        stop = self.n - self.n % self.batch_size if self.drop_last else self.n
        for i in range(0, stop, self.batch_size):
            yield np.sort(order[i : i + self.batch_size])

    def __iter__(self) -> Iterator[list[int]]:
        for b in self.batches():
            yield b.tolist()

    def __len__(self) -> int:
        full, rest = divmod(self.n, self.batch_size)
        return full + (0 if self.drop_last or not rest else 1)


class BatchLoader:
    """Batches of an :class:`IndexDataset` in this process, one gather per batch.

    Args:
        dataset: the dataset.
        batch_size: items per batch.
        shuffle / seed / drop_last: as for :class:`SortedBatchSampler`.

    Iterating gives one epoch; ``set_epoch`` (or iterating again) moves to the next
    permutation.
    """

    def __init__(self, dataset: IndexDataset, batch_size: int = 64, *, shuffle: bool = True,
                 seed: int = 0, drop_last: bool = False) -> None:
        self.dataset = dataset
        self.sampler = SortedBatchSampler(len(dataset), batch_size, shuffle=shuffle,
                                          seed=seed, drop_last=drop_last)
        self._next_epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Choose the permutation of ``epoch``."""
        self._next_epoch = epoch

    def __iter__(self) -> Iterator[Batch]:
        self.sampler.set_epoch(self._next_epoch)
        self._next_epoch += 1
        for idx in self.sampler.batches():
            yield self.dataset.get_batch(idx)

    def __len__(self) -> int:
        return len(self.sampler)


def _whole_batch(batch: Any) -> Any:
    """The collate function of whole batches (``__getitems__`` already built the batch)."""
    return batch


def make_dataloader(dataset: IndexDataset, batch_size: int = 64, *, shuffle: bool = True,
                    seed: int = 0, drop_last: bool = False, num_workers: int = 0,
                    pin_memory: bool = False) -> DataLoader[Batch]:
    """A ``torch.utils.data.DataLoader`` over sorted batches, fetched whole
    (``__getitems__``), optionally in worker processes.

    Call ``loader.batch_sampler.set_epoch(e)`` before each epoch for a new permutation.
    """
    sampler = SortedBatchSampler(len(dataset), batch_size, shuffle=shuffle, seed=seed,
                                 drop_last=drop_last)
    return DataLoader(dataset, batch_sampler=sampler, collate_fn=_whole_batch,
                      num_workers=num_workers, pin_memory=pin_memory,
                      persistent_workers=num_workers > 0)
