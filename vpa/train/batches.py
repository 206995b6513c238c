"""The trainer's view of a dataset: sample sets over the index and its frame cache.

Everything is read through ``DATASET/index`` (built on demand, incrementally): frames come
from the uint8 cache, so an epoch never decodes a PNG. A batch's o and o' are gathered with
one sorted fancy-index, converted to contiguous float (B, C, H, W) in [-1, 1] at batch level,
by a background thread a couple of batches ahead of the training step.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from vpa.constants import STREAM_LABELLED
from vpa.data.build import build_index
from vpa.data.index import DatasetIndex
from vpa.errors import DatasetError
from vpa.images import uint8_to_model
from vpa.models.common import ACTION, ACTION_CHOICE, CONTEXT, NEXT_OBS, OBS

CHOICE_COLUMN = "action_block"  # two-block: which block; a discrete action part


@dataclass
class SampleSet:
    """Rows of one split: frame rows (and next-frame rows, actions, context rows)."""

    frame: np.ndarray  # (N,) rows of the frame cache
    next_frame: np.ndarray  # (N,) rows of the frame after it
    context: np.ndarray  # (N,) rows of the context cache (-1: none)
    action: np.ndarray | None = None  # (N, A) continuous action parts
    choice: np.ndarray | None = None  # (N,) int64 discrete part

    def __len__(self) -> int:
        return int(self.frame.shape[0])


class TrainData:
    """Sample sets of a dataset for training.

    Args:
        index: an opened dataset index.

    Raises:
        DatasetError: the dataset has no transitions.
    """

    def __init__(self, index: DatasetIndex) -> None:
        self.index = index
        # Read the caches into memory once, channels first: a batch is then one contiguous
        # gather and one cast (the datasets are small: 30k 64x64x3 frames are 0.4 GB).
        self.frames = _channels_first(index.frames)  # (N, C, H, W) uint8
        self.contexts = _channels_first(index.context)  # (K, C, H, W) uint8
        c = index.image_shape[2]
        self.channels = c
        ep_of_row = index.column("episode")
        split_of_ep = index.column("split", "episodes")
        ctx_of_ep = index.column("context_row", "episodes")
        frame = index.column("frame")
        nxt = index.column("next_frame")
        ok = nxt >= 0
        if not ok.any():
            raise DatasetError(f"{index.folder}: no transitions (every episode has one frame)")
        self.domain = str(index.column("domain", "episodes")[0]) if index.num_episodes else ""
        self.index_hash = index.index_sha256
        self._ep_ids = index.column("episode_id", "episodes")
        self._split_of_ep = split_of_ep
        cols = [c for c in index.action_columns if c != CHOICE_COLUMN]
        has_action = index.column("has_action").astype(bool) & ok
        stream = index.column("stream")
        labelled = has_action & (stream == STREAM_LABELLED)
        self.has_labelled = bool(labelled.any())
        self.has_context = bool(len(self.contexts)) and bool((ctx_of_ep >= 0).any())
        with_frames = np.unique(ep_of_row[ok])
        self.episodes_without_context = [str(self._ep_ids[e]) for e in with_frames
                                         if ctx_of_ep[e] < 0]
        used = ctx_of_ep[ctx_of_ep >= 0]
        self.context_varies = bool(
            len(used) > 1 and np.any(self.contexts[used] != self.contexts[used[0]]))
        self.action_names = tuple(c[len("action_"):] for c in cols)
        self.n_choices = 2 if CHOICE_COLUMN in index.action_columns else 0
        self._sets: dict[tuple[str, str], SampleSet] = {}
        for split in ("train", "val"):
            in_split = split_of_ep[ep_of_row] == split
            rows = np.flatnonzero(ok & in_split)
            ctx = ctx_of_ep[ep_of_row[rows]]
            self._sets[("pairs", split)] = SampleSet(frame[rows], nxt[rows], ctx)
            lrows = np.flatnonzero(labelled & in_split)
            act = np.stack([index.column(c)[lrows] for c in cols], axis=1) if cols else None
            choice = None
            if self.n_choices:
                choice = np.clip(np.rint(index.column(CHOICE_COLUMN)[lrows]), 0, 1).astype(np.int64)
            self._sets[("labelled", split)] = SampleSet(
                frame[lrows], nxt[lrows], ctx_of_ep[ep_of_row[lrows]], act, choice)
        lab = self._sets[("labelled", "train")]
        if lab.action is not None and len(lab):
            self.action_mean = lab.action.mean(axis=0)
        else:
            self.action_mean = np.zeros(len(cols))
        self.action_low, self.action_high = _action_bounds(self.domain, cols, index.stats)

    def episode_ids(self, split: str) -> list[str]:
        """Ids of the episodes in ``split``."""
        return [str(e) for e, s in zip(self._ep_ids, self._split_of_ep, strict=True) if s == split]

    def count(self, kind: str, split: str) -> int:
        """Samples of ``kind`` (``pairs``/``labelled``) in ``split``."""
        return len(self._sets[(kind, split)])

    def num_batches(self, kind: str, split: str, batch_size: int, max_batches: int = 0) -> int:
        """Batches one epoch yields."""
        n = -(-self.count(kind, split) // batch_size)
        return min(n, max_batches) if max_batches else n

    def batches(self, kind: str, split: str, batch_size: int, rng: np.random.Generator, *,
                max_batches: int = 0, device: torch.device | None = None,
                context: bool = True, prefetch: int = 2,
                shard: Any = None) -> Iterator[dict[str, Tensor]]:
        """Shuffled batches of one epoch (the last one may be smaller).

        Args:
            kind: ``pairs`` (every stream) or ``labelled``.
            split: ``train`` or ``val``.
            batch_size: samples per batch.
            rng: draws the order.
            max_batches: stop after this many (0: the whole split).
            device: where the tensors go.
            context: gather the context images too (when the dataset has them); jobs that
                do not read them save a third image gather per batch.
            prefetch: batches a background thread prepares ahead while the model computes
                (0: none). The batches and their order do not depend on it.
            shard: a :class:`vpa.train.distributed.World`: yield this rank's contiguous
                share of each batch (the distributed sampler; None: whole batches).

        Raises:
            DatasetError: ``kind`` is unknown.
        """
        if (kind, split) not in self._sets:
            raise DatasetError(f"unknown sample set {kind!r}/{split!r}")
        made = self._batches(self._sets[(kind, split)], kind, split, batch_size, rng,
                             max_batches, device, context, shard)
        return _prefetched(made, prefetch) if prefetch > 0 else made

    def _batches(self, s: SampleSet, kind: str, split: str, batch_size: int,
                 rng: np.random.Generator, max_batches: int, device: torch.device | None,
                 context: bool, shard: Any) -> Iterator[dict[str, Tensor]]:
        order = rng.permutation(len(s))
        n = self.num_batches(kind, split, batch_size, max_batches)
        for b in range(n):
            idx = np.sort(order[b * batch_size:(b + 1) * batch_size])
            if shard is not None:
                from vpa.train.distributed import shard_rows

                idx = shard_rows(idx, shard)
                if not len(idx):
                    break
            # o and o' in one gather and one conversion: (2B, C, H, W), split into two views
            both = self._images(self.frames, np.concatenate([s.frame[idx], s.next_frame[idx]]),
                                device)
            out = {OBS: both[:len(idx)], NEXT_OBS: both[len(idx):]}
            if context and self.has_context:
                rows = np.maximum(s.context[idx], 0)  # C3IGAN refuses data with gaps
                out[CONTEXT] = self._images(self.contexts, rows, device)
            if s.action is not None:
                out[ACTION] = torch.as_tensor(s.action[idx], dtype=torch.float32, device=device)
            if s.choice is not None:
                out[ACTION_CHOICE] = torch.as_tensor(s.choice[idx], device=device)
            yield out

    @staticmethod
    def _images(cache: np.ndarray, rows: np.ndarray, device: torch.device | None) -> Tensor:
        # Contiguous (B, C, H, W) floats: a channels-last batch made the convolutions ~15%
        # slower on the CPU (small CIGAN step, batch 64: 470 -> 390 ms).
        x = torch.from_numpy(cache[rows])  # (B, C, H, W) uint8, a fresh contiguous array
        return uint8_to_model(x, device)


def _channels_first(cache: np.ndarray) -> np.ndarray:
    """(N, H, W, C) uint8 (memory-mapped) -> (N, C, H, W) uint8 in memory."""
    return np.ascontiguousarray(np.asarray(cache).transpose(0, 3, 1, 2))


_END = object()


def _prefetched(items: Iterator[dict[str, Tensor]], depth: int
                ) -> Iterator[dict[str, Tensor]]:
    """``items``, produced by a background thread up to ``depth`` ahead.

    Gathering and converting a batch (numpy fancy indexing, torch casts) releases the GIL,
    so it overlaps with the training step. An error in the thread is raised here; closing
    the iterator early (``break``) stops the thread.
    """
    q: queue.Queue[Any] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item: Any) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            for item in items:
                if not put(item):
                    return
            put(_END)
        except BaseException as exc:  # handed to the consumer, raised there
            put(exc)

    thread = threading.Thread(target=work, name="vpa-batches", daemon=True)
    thread.start()
    try:
        while True:
            item = q.get()
            if item is _END:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        thread.join()


def _action_bounds(domain: str, cols: list[str],
                   stats: dict) -> tuple[np.ndarray, np.ndarray]:
    """The action range: the simulated domain's own bounds, else the data's min/max."""
    from vpa.sim import ENV_NAMES, make_env

    names = [c[len("action_"):] for c in cols]
    if domain in ENV_NAMES:
        env = make_env(domain)
        try:
            pos = {n: i for i, n in enumerate(env.action_names)}
            if all(n in pos for n in names):
                idx = [pos[n] for n in names]
                return (np.asarray(env.action_low, float)[idx],
                        np.asarray(env.action_high, float)[idx])
        finally:
            env.close()
    a = stats.get("action", {})
    where = {c: i for i, c in enumerate(a.get("columns", []))}
    low = np.array([a["min"][where[c]] for c in cols], dtype=float) if cols else np.zeros(0)
    high = np.array([a["max"][where[c]] for c in cols], dtype=float) if cols else np.zeros(0)
    return low, np.where(high <= low, low + 1e-3, high)


def load_train_data(dataset: str | Path, *, seed: int = 0,
                    val_fraction: float = 0.1) -> TrainData:
    """Open the index of ``dataset`` (built or updated first when missing, stale or split
    with another seed or fraction), then its sample sets. ``dataset`` may be a URI
    (:mod:`vpa.log.remote`): the index is then built in its local cache directory.

    An index that is fresh and split as asked is only read, never rewritten: several jobs
    can train from one dataset at the same time.

    Raises:
        DatasetError: no such folder, no episodes, or no transitions.
    """
    from vpa.data.build import BuildConfig
    from vpa.log.remote import dataset_folder

    dataset = dataset_folder(dataset)  # a URI (s3://...): its local cache, updated
    want = BuildConfig(seed=seed, val_fraction=val_fraction)
    try:
        index = DatasetIndex.open(dataset)
        if index.provenance.get("config") == asdict(want):
            return TrainData(index)
    except DatasetError:
        pass  # no index yet, or a stale one: build it
    build_index(dataset, config=want)
    return TrainData(DatasetIndex.open(dataset))
