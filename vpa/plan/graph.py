"""Graph planning: A* over the encodings of the recorded frames (ours, not in the paper).

The paper's A* (:mod:`vpa.plan.astar`) grows its graph by sampling successors from the learned
transition P(s'|s). Here the nodes are instead Q's means of the frames the CIGAN was trained on,
and the edges are what the data shows to be one move apart:

- every recorded transition (o_t, o_t+1), both ways, and
- each node's ``neighbours`` nearest nodes in latent space (made symmetric), unless the two
  frames differ in more pixels than recorded moves do: such a link costs 1000 times its
  length (``frame_check``; Q's latent space has wormholes, links between frames far apart
  that A* would take as shortcuts),

with Euclidean edge costs. The start and goal encodings are linked to their ``connect``
nearest nodes; A* with the Euclidean heuristic (times ``relaxation``) finds the path, and the
planner decodes it with G like any latent path. With ``redraw_retries`` the planner checks
the decoded images against the nodes' recorded frames and searches again around the nodes G
draws wrong (``search(avoid=...)``; :meth:`vpa.plan.planner.Planner` does the decoding).
Why: a straight line between two encodings passes through latents no frame maps to, where G
fades the block out, and it goes through the wall; the nodes of this graph are latents of
real frames (which G, with recalibrated BatchNorm, reconstructs), and its edges join frames
about as far apart as the data's own moves.
Measured on the block-wall data (31.5k frames, small preset, recalibrated): the longest of
the 444k edges joins block positions 0.073 apart (a recorded move: up to 0.071), none joins
two states on either side of the wall, and every one of the suite's 20 paths goes around it
(1.3–1.9× the straight line).

    graph = LatentGraph.build(cigan, DatasetIndex.open("data/block-wall"), GraphConfig())
    found = graph.search(start_latent, goal_latent)   # found.latents (M+2, S)

Shape legend: N nodes (frames), S latent size, K neighbours.
"""

from __future__ import annotations

import hashlib
import heapq
import json
import os
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from vpa.data.index import DatasetIndex, file_sha256
from vpa.errors import PlanError
from vpa.images import to_tensor
from vpa.models.cigan import CIGAN
from vpa.plan.config import GraphConfig as GraphConfig  # re-exported

ENCODE_BATCH = 512
DISTANCE_ROWS = 1024
PIXEL_BATCH = 2048
PIXEL_TOLERANCE = 32
"""A pixel has changed when some channel differs by more than this (of 255)."""
PIXEL_SAMPLE = 20_000
"""Recorded transitions measured for ``frame_check``'s quantile (a seeded sample)."""
FLAGGED_LINK_FACTOR = 1000.0
"""How many times its length a link that fails ``frame_check`` costs (kept, so that a graph
the check would cut in two still finds a path)."""
CACHE_DIR = "graph-cache"
"""Where :func:`graph_for_run` keeps built graphs inside a CIGAN run folder."""
_ARRAYS = ("latents", "rows", "indptr", "indices", "weights")


@dataclass
class GraphPath:
    """One search's result.

    Attributes:
        latents: (M+2, S) float32: the start encoding, M node latents, the goal encoding.
        nodes: (M,) frame rows of the dataset the path passes through.
        expansions: nodes expanded.
        seconds: wall time.
        node_ids: (M,) the graph's node indices of ``nodes`` (for ``search(avoid=...)``).
    """

    latents: np.ndarray
    nodes: np.ndarray
    expansions: int
    seconds: float
    node_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def stats(self) -> dict[str, float | int]:
        """JSON-able counters."""
        return {"expansions": self.expansions, "seconds": self.seconds,
                "hops": len(self.latents) - 1, "nodes": len(self.nodes)}


class LatentGraph:
    """The encodings of a dataset's frames, linked as in the module docstring.

    Attributes:
        latents: (N, S) float32 node latents.
        rows: (N,) the dataset frame row of each node.
        indptr / indices / weights: the edges in CSR form (node i's neighbours are
            ``indices[indptr[i]:indptr[i+1]]``, at latent distances ``weights[...]``).
        build_seconds: time taken by :meth:`build`.
        frames: the dataset's frame cache (memory-mapped), for :meth:`frame`.
    """

    def __init__(self, latents: np.ndarray, rows: np.ndarray, indptr: np.ndarray,
                 indices: np.ndarray, weights: np.ndarray, build_seconds: float = 0.0,
                 frames: np.ndarray | None = None) -> None:
        self.frames = frames
        self.latents = latents
        self.rows = rows
        self.indptr = indptr
        self.indices = indices
        self.weights = weights
        self.build_seconds = build_seconds

    @property
    def num_nodes(self) -> int:
        """N."""
        return len(self.latents)

    @property
    def num_edges(self) -> int:
        """Directed edges (each link counts twice)."""
        return len(self.indices)

    @classmethod
    def build(cls, cigan: CIGAN, index: DatasetIndex, config: GraphConfig | None = None
              ) -> LatentGraph:
        """Encode the frames of ``index`` with Q's mean and link them.

        Raises:
            PlanError: the dataset has fewer frames than ``neighbours + 1``, or other images
                than the CIGAN makes.
        """
        cfg = config or GraphConfig()
        problems = cfg.problems()
        if problems:
            raise PlanError("; ".join(problems))
        t0 = time.perf_counter()
        frames = index.frames
        if frames.shape[-1] != cigan.config.channels:
            raise PlanError(f"{index.folder}: {frames.shape[-1]}-channel frames, the CIGAN makes "
                            f"{cigan.config.channels}; plan with the dataset it was trained on")
        n_all = len(frames)
        rows = np.arange(n_all)
        if cfg.max_frames and cfg.max_frames < n_all:
            rows = np.sort(np.random.default_rng(cfg.seed).choice(n_all, cfg.max_frames,
                                                                  replace=False))
        if len(rows) < cfg.neighbours + 1:
            raise PlanError(f"{index.folder}: {len(rows)} frames cannot give every node "
                            f"{cfg.neighbours} neighbours; record more or lower neighbours")
        latents = encode_frames(cigan, frames, rows)
        knn = nearest(latents, cfg.neighbours)  # (N, K)
        n = len(rows)
        src = [np.repeat(np.arange(n), cfg.neighbours)]
        dst = [knn.ravel()]
        node_of = np.full(n_all, -1, dtype=np.int64)
        node_of[rows] = np.arange(n)
        a = node_of[index.column("frame")]
        b_raw = index.column("next_frame")  # -1 after an episode's last frame
        b = np.where(b_raw >= 0, node_of[np.maximum(b_raw, 0)], -1)
        recorded = (a >= 0) & (b >= 0)  # both ends are nodes (not left out by max_frames)
        src.append(a[recorded])
        dst.append(b[recorded])
        i = np.concatenate(src + dst)  # both directions
        j = np.concatenate(dst + src)
        keep = i != j
        code = np.unique(i[keep].astype(np.int64) * n + j[keep])
        i, j = code // n, code % n  # sorted by i, then j
        indptr = np.searchsorted(i, np.arange(n + 1)).astype(np.int64)
        weights = np.linalg.norm(latents[i] - latents[j], axis=1).astype(np.float64)
        if cfg.frame_check:
            rec_code = np.unique(np.concatenate([a[recorded] * n + b[recorded],
                                                 b[recorded] * n + a[recorded]]))
            flagged = _flagged_links(code, n, rows, frames, rec_code, cfg)
            weights[flagged] *= FLAGGED_LINK_FACTOR
        return cls(latents, rows, indptr, j.astype(np.int64), weights,
                   time.perf_counter() - t0, frames=frames)

    def save(self, path: Path) -> bool:
        """Write the graph (not its frames) to ``path`` atomically; False when it cannot be."""
        tmp = path.with_name(f"{path.name}.{os.getpid()}.partial")  # one per writer
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with tmp.open("wb") as f:
                np.savez(f, **{k: getattr(self, k) for k in _ARRAYS})
                f.flush()
                os.fsync(f.fileno())
            tmp.replace(path)
        except OSError:
            tmp.unlink(missing_ok=True)
            return False
        return True

    @classmethod
    def load(cls, path: Path, frames: np.ndarray | None = None) -> LatentGraph | None:
        """A graph written by :meth:`save`, or None when there is none or it is unreadable."""
        if not path.is_file():
            return None
        t0 = time.perf_counter()
        try:
            with np.load(path) as z:
                arrays = {k: z[k] for k in _ARRAYS}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return None
        n = len(arrays["latents"])
        if (len(arrays["rows"]) != n or len(arrays["indptr"]) != n + 1
                or len(arrays["indices"]) != len(arrays["weights"])
                or (frames is not None and n and int(arrays["rows"].max()) >= len(frames))):
            return None
        return cls(**arrays, build_seconds=time.perf_counter() - t0, frames=frames)

    def frame(self, row: int) -> np.ndarray:
        """The recorded frame of dataset row ``row`` (uint8 (64, 64, C)).

        Raises:
            PlanError: the graph was made without its frames.
        """
        if self.frames is None:
            raise PlanError("this graph keeps no frames; build it with LatentGraph.build")
        return np.array(self.frames[row])

    def search(self, start: np.ndarray, goal: np.ndarray, *, connect: int = 10,
               relaxation: float = 1.0, avoid: np.ndarray | None = None) -> GraphPath:
        """A* from ``start`` to ``goal`` (latents (S,)) through the graph.

        ``avoid``: (N,) bool, nodes that cost ``FLAGGED_LINK_FACTOR`` times the link's
        length to enter (the redraw check's bad nodes); None: none.

        Raises:
            PlanError: no path (the start's and the goal's nodes lie in different components).
        """
        t0 = time.perf_counter()
        start = np.asarray(start, dtype=np.float64)
        goal = np.asarray(goal, dtype=np.float64)
        n = self.num_nodes
        d_start = np.linalg.norm(self.latents - start, axis=1)  # (N,)
        h = np.linalg.norm(self.latents - goal, axis=1)  # (N,): exact last hop, admissible
        k = min(connect, n)
        firsts = np.argpartition(d_start, k - 1)[:k]
        lasts = set(np.argpartition(h, k - 1)[:k].tolist())
        goal_node = n  # virtual: reached from the goal's nearest nodes
        factor = [1.0] * n if avoid is None else np.where(
            np.asarray(avoid, dtype=bool), FLAGGED_LINK_FACTOR, 1.0).tolist()
        heap: list[tuple[float, float, int, int]] = [
            (float(d_start[j] * factor[j] + relaxation * h[j]), float(d_start[j] * factor[j]),
             int(j), -1) for j in firsts]
        heapq.heapify(heap)
        parent: dict[int, int] = {}
        expansions = 0
        indptr, indices, weights = self.indptr, self.indices, self.weights
        while heap:
            _, g, node, par = heapq.heappop(heap)
            if node in parent:
                continue
            parent[node] = par
            if node == goal_node:
                chain = []
                at = par
                while at >= 0:
                    chain.append(at)
                    at = parent[at]
                nodes = np.array(chain[::-1], dtype=np.int64)
                latents = np.concatenate([start[None], self.latents[nodes], goal[None]])
                return GraphPath(latents.astype(np.float32), self.rows[nodes], expansions,
                                 time.perf_counter() - t0, node_ids=nodes)
            expansions += 1
            if node in lasts:
                heapq.heappush(heap, (g + float(h[node]), g + float(h[node]), goal_node, node))
            lo, hi = indptr[node], indptr[node + 1]
            for nb, w in zip(indices[lo:hi].tolist(), weights[lo:hi].tolist(), strict=True):
                if nb not in parent:
                    g2 = g + w * factor[nb]
                    heapq.heappush(heap, (g2 + relaxation * float(h[nb]), g2, nb, node))
        raise PlanError(f"no plan found: the graph of {n} recorded frames has no path from the "
                        f"start's nearest frames to the goal's ({expansions} expanded); record "
                        "episodes that join them or plan with --planner interpolate")


def graph_for_run(cigan: CIGAN, config: GraphConfig, trained_on: str,
                  run: str | Path | None = None) -> LatentGraph:
    """The graph of ``config.dataset``, or else of ``trained_on`` (the CIGAN run's dataset).

    With ``run`` (the CIGAN's run folder) the built graph is kept in ``run/graph-cache/`` under
    a key of the checkpoint's and the index's sha256 and the graph settings, and read back from
    there next time (a projection: delete it and it is rebuilt). A cache that cannot be written
    (a read-only run) is skipped; one that cannot be read is rebuilt.

    Raises:
        PlanError: neither names a dataset.
        DatasetError: the dataset is missing or its index is stale.
    """
    from vpa.train.checkpoint import checkpoint_path  # here: vpa.train loads the trainer

    folder = config.dataset or trained_on
    if not folder:
        raise PlanError("the graph planner needs the frames the CIGAN was trained on and its "
                        "run records no dataset; name it with --set plan.graph.dataset=DIR "
                        "(vpa plan: graph.dataset, vpa eval: act.plan.graph.dataset) or plan "
                        "another way (--planner interpolate)")
    index = DatasetIndex.open(folder)
    cache = None
    if run is not None and checkpoint_path(run).is_file():
        key = hashlib.sha256(json.dumps([file_sha256(checkpoint_path(run)), index.index_sha256,
                                         list(config.key())]).encode()).hexdigest()[:16]
        cache = Path(run) / CACHE_DIR / f"{key}.npz"
        loaded = LatentGraph.load(cache, index.frames)
        if loaded is not None:
            return loaded
    graph = LatentGraph.build(cigan, index, config)
    if cache is not None:
        graph.save(cache)
    return graph


def changed_pixels(frames: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P,) pixels that differ between ``frames[a]`` and ``frames[b]`` (by more than
    ``PIXEL_TOLERANCE`` in some channel), in chunks.

    Why the graph checks its links in pixels: Q's latent space is not faithful everywhere.
    On the two-block data (small preset) 0.3% of the nearest-neighbour links join frames
    whose second block lies 0.7-1 m away (a recorded move: under 0.1 m), and A* takes exactly
    such shortcuts: 11 of the suite's 50 paths had one. Their frames differ in 174-266 pixels
    (10th-90th percentile), where 90% of recorded transitions differ in at most 125.
    """
    out = np.empty(len(a), dtype=np.int64)
    for lo in range(0, len(a), PIXEL_BATCH):
        x = np.asarray(frames[a[lo:lo + PIXEL_BATCH]])
        y = np.asarray(frames[b[lo:lo + PIXEL_BATCH]])
        d = np.maximum(x, y)
        d -= np.minimum(x, y)  # |x - y| without leaving uint8 (2x faster than int16)
        out[lo:lo + PIXEL_BATCH] = (d.max(axis=-1) > PIXEL_TOLERANCE).sum(axis=(1, 2))
    return out


def _flagged_links(code: np.ndarray, n: int, rows: np.ndarray, frames: np.ndarray,
                   recorded: np.ndarray, cfg: GraphConfig) -> np.ndarray:
    """(L,) bool: the links (codes i·n + j) that fail ``cfg.frame_check`` (recorded ones
    never do; both directions of a link alike)."""
    is_rec = np.isin(code, recorded)
    rec = code[is_rec]
    rec = rec[rec // n < rec % n]  # one direction of each
    if len(rec) > PIXEL_SAMPLE:
        rec = np.random.default_rng(cfg.seed).choice(rec, PIXEL_SAMPLE, replace=False)
    flagged = np.zeros(len(code), dtype=bool)
    if not len(rec):
        return flagged
    cap = float(np.quantile(changed_pixels(frames, rows[rec // n], rows[rec % n]),
                            cfg.frame_check))
    i, j = code // n, code % n
    one = ~is_rec & (i < j)  # each link once
    bad = one.copy()
    bad[one] = changed_pixels(frames, rows[i[one]], rows[j[one]]) > cap
    bad_code = code[bad]
    return bad | (~is_rec & np.isin(j * n + i, bad_code))


def encode_frames(cigan: CIGAN, frames: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Q's means of ``frames[rows]``: (N, S) float32, in eval mode, in batches."""
    was_training = cigan.training
    cigan.eval()
    device = next(cigan.parameters()).device
    out = []
    with torch.no_grad():
        for lo in range(0, len(rows), ENCODE_BATCH):
            batch = np.ascontiguousarray(frames[rows[lo:lo + ENCODE_BATCH]])
            out.append(cigan.encode_q(to_tensor(batch, device)).cpu().numpy())
    cigan.train(was_training)
    return np.concatenate(out).astype(np.float32)


def nearest(latents: np.ndarray, k: int) -> np.ndarray:
    """(N, k) indices of each row's k nearest other rows (Euclidean), in chunks of rows."""
    x = torch.as_tensor(latents)
    out = []
    for lo in range(0, len(x), DISTANCE_ROWS):
        d = torch.cdist(x[lo:lo + DISTANCE_ROWS], x)  # (R, N)
        r = torch.arange(d.shape[0])
        d[r, r + lo] = float("inf")  # not its own neighbour
        out.append(d.topk(k, dim=1, largest=False).indices.numpy())
    return np.concatenate(out).astype(np.int64)
