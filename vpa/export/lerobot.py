"""Export a dataset in the LeRobot v3 layout, so our episodes work in that ecosystem.

    export_lerobot("datasets/rope", "exports/rope-lerobot", fps=10)

    meta/info.json                        codebase_version v3.0, features, fps, splits, paths
    meta/stats.json                       min/max/mean/std/count and q01/q10/q50/q90/q99 per
                                          feature (images: per channel, (C, 1, 1), in [0, 1])
    meta/tasks.parquet                    task (the pandas index) → task_index
    meta/episodes/chunk-000/file-000.parquet
                                          one row per episode: episode_index, tasks, length,
                                          data/chunk_index, data/file_index,
                                          dataset_from_index, dataset_to_index, stats/...,
                                          vpa.episode_id, vpa.from_step, vpa.sha256,
                                          vpa.stream, vpa.split
    data/chunk-000/file-000.parquet       one row per frame: observation.images.camera (PNG
                                          bytes in the {bytes, path} image struct),
                                          observation.images.context, observation.state,
                                          action, timestamp, frame_index, episode_index, index,
                                          task_index, next.done (and vpa.has_action with
                                          observations); the Hugging Face ``features`` are
                                          embedded in the schema metadata, as lerobot writes
                                          them, so ``datasets`` decodes the images

By default the export holds what a policy learns from: the frames that have an action (the
action at t leads from frame t to t + 1). A LeRobot episode is one run of consecutive labelled
frames of a vpa episode (usually all of it but its last frame); observation episodes and
the frame after an episode's last action are left out. ``observations=True`` exports every
frame instead: frames without an action carry zeros and ``vpa.has_action = false`` (which
LeRobot does not read: filter on it before training).

Frames come from the index's frame cache (the index must be up to date). Episodes are ordered
train first, then val, so ``splits`` are the ranges LeRobot expects. The export is written to
a temporary folder and renamed into place when complete.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vpa import __version__
from vpa.data.index import DatasetIndex
from vpa.errors import DatasetError
from vpa.log.schema import encode_png

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
IMAGE_TYPE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
KEY_IMAGE = "observation.images.camera"
KEY_CONTEXT = "observation.images.context"
KEY_STATE = "observation.state"
KEY_ACTION = "action"
KEY_HAS_ACTION = "vpa.has_action"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # lerobot's: q01 ... q99 (QUANTILES normalisation)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)


def _stats(values: np.ndarray) -> dict[str, list[float]]:
    """Stats over axis 0 of (N, D) values."""
    if values.shape[0] == 0:
        z = [0.0] * values.shape[1]
        return {"min": z, "max": z, "mean": z, "std": z, "count": [0],
                **{k: z for k in QUANTILE_KEYS}}
    v = values.astype(np.float64)
    qs = np.quantile(v, QUANTILES, axis=0)  # (5, D)
    return {"min": v.min(0).tolist(), "max": v.max(0).tolist(), "mean": v.mean(0).tolist(),
            "std": v.std(0).tolist(), "count": [int(v.shape[0])],
            **{k: q.tolist() for k, q in zip(QUANTILE_KEYS, qs, strict=True)}}


def _image_stats(frames: np.ndarray, rows: np.ndarray) -> dict[str, Any]:
    """Per-channel stats of uint8 frames ``frames[rows]``, in [0, 1], shaped (C, 1, 1).

    Exact: a 256-bin histogram per channel gives the mean, std, extremes and quantiles of
    uint8 pixels without holding them as floats.
    """
    c = frames.shape[3]
    hist = np.zeros((c, 256), dtype=np.int64)
    for start in range(0, len(rows), 4096):
        block = np.asarray(frames[rows[start : start + 4096]]).reshape(-1, c)
        for ch in range(c):
            hist[ch] += np.bincount(block[:, ch], minlength=256)
    levels = np.arange(256, dtype=np.float64) / 255.0
    n = np.maximum(hist.sum(1), 1)
    mean = hist @ levels / n
    std = np.sqrt(np.maximum(hist @ (levels * levels) / n - mean * mean, 0.0))
    seen = hist > 0
    lo = np.where(seen.any(1), seen.argmax(1), 0) / 255.0
    hi = np.where(seen.any(1), 255 - seen[:, ::-1].argmax(1), 0) / 255.0
    cdf = np.cumsum(hist, axis=1)

    def shaped(x: np.ndarray) -> list[list[list[float]]]:
        return [[[float(v)]] for v in x]

    out = {"min": shaped(lo), "max": shaped(hi), "mean": shaped(mean), "std": shaped(std),
           "count": [len(rows)]}
    for key, q in zip(QUANTILE_KEYS, QUANTILES, strict=True):
        # the smallest level whose cumulative count reaches q of the pixels
        level = np.array([np.searchsorted(cdf[ch], q * cdf[ch, -1]) for ch in range(c)])
        out[key] = shaped(np.minimum(level, 255) / 255.0)
    return out


def _pandas_index_metadata(index_col: str, columns: list[tuple[str, str]]) -> bytes:
    """The ``pandas`` schema metadata that makes ``index_col`` the index of
    ``pd.read_parquet`` (what ``Table.from_pandas`` writes)."""
    cols = [{"name": n, "field_name": n, "pandas_type": t,
             "numpy_type": "object" if t == "unicode" else t, "metadata": None}
            for n, t in columns]
    meta = {"index_columns": [index_col],
            "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                                "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": cols, "creator": {"library": "pyarrow", "version": pa.__version__},
            "pandas_version": "2.2.0"}
    return json.dumps(meta).encode()


def export_lerobot(folder: str | Path, out: str | Path, *, fps: float = 10.0,
                   task: str | None = None, streams: list[str] | None = None,
                   observations: bool = False) -> dict[str, Any]:
    """Write ``folder``'s episodes to ``out`` in the LeRobot v3 layout.

    Args:
        folder: the dataset folder (its index must be fresh: ``vpa build``).
        out: the folder to create (must not exist, or be empty).
        fps: frames per second (timestamps are frame_index / fps).
        task: the task text of every episode (default: one task per domain,
            ``"manipulate the <domain>"``).
        streams: streams to export (None: all).
        observations: export every frame, the ones without an action too (zeros, flagged
            ``vpa.has_action = false``); by default only frames with an action.

    Returns:
        The ``info.json`` content.

    Raises:
        DatasetError: no or stale index, ``out`` not empty, nothing selected.
    """
    if fps <= 0:
        raise DatasetError(f"fps must be > 0, got {fps}")
    index = DatasetIndex.open(folder)
    dest = Path(out)
    if dest.exists() and (not dest.is_dir() or any(dest.iterdir())):
        raise DatasetError(f"{dest} exists and is not an empty folder; exports never "
                           "overwrite (choose a new --out)")
    mask = index.episode_mask(None, streams)
    if not mask.any():
        raise DatasetError(f"{folder}: no episodes of streams {streams} to export")
    split = index.column("split", "episodes")
    selected = np.flatnonzero(mask)
    order = np.concatenate([selected[split[selected] == "train"],
                            selected[split[selected] == "val"]])
    segments = _segments(index, order, observations)
    if not segments:
        raise DatasetError(f"{folder}: none of the {len(order)} selected episode(s) has an "
                           "action; a LeRobot policy learns from (frame, action) pairs. Pass "
                           "--with-observations to export the frames anyway (actions zero, "
                           "vpa.has_action false)")
    tmp = dest.with_name(f".{dest.name}.partial-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        info = _write(index, tmp, segments, fps, task, observations)
        if dest.exists():
            dest.rmdir()
        os.rename(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return info


def _has_action(index: DatasetIndex) -> np.ndarray:
    """(N,) bool: the frame has every action column finite."""
    cols = index.action_columns
    if not cols:
        return np.zeros(index.frames.shape[0], dtype=bool)
    acts = np.stack([index.column(k) for k in cols], 1)
    return np.all(np.isfinite(acts), axis=1)


def _segments(index: DatasetIndex, order: np.ndarray, observations: bool
              ) -> list[tuple[int, np.ndarray, str]]:
    """(source episode, frame rows, split) of every LeRobot episode, train first.

    With ``observations`` an episode is exported whole; otherwise each run of consecutive
    frames with an action becomes one episode (LeRobot's timestamps are frame_index / fps, so
    an episode may have no holes).
    """
    offsets = index.column("frame_offset", "episodes")
    lengths = index.column("length", "episodes").astype(np.int64)
    split = index.column("split", "episodes")
    has = _has_action(index)
    out: list[tuple[int, np.ndarray, str]] = []
    for e in order:
        rows = np.arange(offsets[e], offsets[e] + lengths[e])
        if observations:
            out.append((int(e), rows, str(split[e])))
            continue
        keep = has[rows]
        # run boundaries: where keep switches on / off
        edges = np.flatnonzero(np.diff(np.concatenate([[0], keep.astype(np.int8), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            out.append((int(e), rows[a:b], str(split[e])))
    return out


def hf_features(features: dict[str, Any]) -> dict[str, Any]:
    """The Hugging Face ``datasets`` features of the data parquet's columns (what lerobot's
    ``get_hf_features_from_features`` builds), as ``Features.to_dict()`` writes them."""
    out: dict[str, Any] = {}
    for key, ft in features.items():
        if ft["dtype"] == "video":
            continue
        if ft["dtype"] == "image":
            out[key] = {"_type": "Image"}
        elif ft["shape"] == [1]:
            out[key] = {"dtype": ft["dtype"], "_type": "Value"}
        else:
            out[key] = {"feature": {"dtype": ft["dtype"], "_type": "Value"},
                        "length": ft["shape"][0], "_type": "Sequence"}
    return out


def _write(index: DatasetIndex, root: Path, segments: list[tuple[int, np.ndarray, str]],
           fps: float, task: str | None, observations: bool) -> dict[str, Any]:
    (root / "meta").mkdir(parents=True)
    h, w, c = index.image_shape
    frames = index.frames
    domains = index.column("domain", "episodes")
    steps = index.column("step").astype(np.int64)
    ctx_rows = index.column("context_row", "episodes")
    eps = np.array([e for e, _, _ in segments])
    with_context = bool(np.all(ctx_rows[eps] >= 0))
    act_cols, st_cols = index.action_columns, index.state_columns
    acts = (np.stack([index.column(k) for k in act_cols], 1) if act_cols
            else np.zeros((frames.shape[0], 0)))
    sts = (np.stack([index.column(k) for k in st_cols], 1) if st_cols
           else np.zeros((frames.shape[0], 0)))
    has_action = _has_action(index)
    tasks = [task] if task else sorted({f"manipulate the {d}" for d in domains[eps]})
    task_of = {t: i for i, t in enumerate(tasks)}

    image_feature = {"dtype": "image", "shape": [h, w, c],
                     "names": ["height", "width", "channels"]}
    features: dict[str, Any] = {KEY_IMAGE: dict(image_feature)}
    if with_context:
        features[KEY_CONTEXT] = dict(image_feature)
    if st_cols:
        features[KEY_STATE] = {"dtype": "float32", "shape": [len(st_cols)],
                               "names": [k[len("state_"):] for k in st_cols]}
    if act_cols:
        features[KEY_ACTION] = {"dtype": "float32", "shape": [len(act_cols)],
                                "names": [k[len("action_"):] for k in act_cols]}
    for key in ("timestamp",):
        features[key] = {"dtype": "float32", "shape": [1], "names": None}
    for key in ("frame_index", "episode_index", "index", "task_index"):
        features[key] = {"dtype": "int64", "shape": [1], "names": None}
    features["next.done"] = {"dtype": "bool", "shape": [1], "names": None}
    if observations:
        features[KEY_HAS_ACTION] = {"dtype": "bool", "shape": [1], "names": None}
    schema_meta = {b"huggingface": json.dumps(
        {"info": {"features": hf_features(features)}}).encode()}

    episode_rows: list[dict[str, Any]] = []
    writer: pq.ParquetWriter | None = None
    file_no, file_bytes, global_index = 0, 0, 0
    n_train = sum(sp == "train" for _, _, sp in segments)
    ids = index.column("episode_id", "episodes")
    try:
        for new_idx, (e, rows, ep_split) in enumerate(segments):
            n = len(rows)
            ep_task = task if task else f"manipulate the {domains[e]}"
            table = _episode_table(index, rows, new_idx, global_index, task_of[ep_task], fps,
                                   acts, sts, has_action, with_context, ctx_rows[e],
                                   observations)
            table = table.replace_schema_metadata(schema_meta)
            if writer is not None and file_bytes > DATA_FILE_MB << 20:
                writer.close()
                writer, file_no, file_bytes = None, file_no + 1, 0
            if writer is None:
                path = root / DATA_PATH.format(chunk_index=file_no // CHUNKS_SIZE,
                                               file_index=file_no % CHUNKS_SIZE)
                path.parent.mkdir(parents=True, exist_ok=True)
                writer = pq.ParquetWriter(path, table.schema, compression="zstd")
            writer.write_table(table)
            file_bytes += table.nbytes
            row: dict[str, Any] = {
                "episode_index": new_idx, "tasks": [ep_task], "length": n,
                "data/chunk_index": file_no // CHUNKS_SIZE,
                "data/file_index": file_no % CHUNKS_SIZE,
                "dataset_from_index": global_index, "dataset_to_index": global_index + n,
                "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
            ep_stats = _feature_stats(index, rows, acts[rows], sts[rows], has_action[rows],
                                      np.arange(n), global_index, fps, task_of[ep_task],
                                      new_idx, act_cols, st_cols,
                                      ctx_rows[[e]] if with_context else None)
            for feat, stats in ep_stats.items():
                for name, value in stats.items():
                    row[f"stats/{feat}/{name}"] = value
            row.update({"vpa.episode_id": str(ids[e]), "vpa.from_step": int(steps[rows[0]]),
                        "vpa.sha256": str(index.column("sha256", "episodes")[e]),
                        "vpa.stream": str(index.column("stream", "episodes")[e]),
                        "vpa.split": ep_split})
            episode_rows.append(row)
            global_index += n
    finally:
        if writer is not None:
            writer.close()

    all_rows = [rows for _, rows, _ in segments]
    every = np.concatenate(all_rows)
    n_frames = len(every)
    ep_of_row = np.concatenate([np.full(len(r), i) for i, r in enumerate(all_rows)])
    frame_index = np.concatenate([np.arange(len(r)) for r in all_rows])
    task_index = np.concatenate([
        np.full(len(r), task_of[task if task else f"manipulate the {domains[e]}"])
        for e, r, _ in segments])
    stats = _feature_stats(index, every, acts[every], sts[every], has_action[every],
                           frame_index, 0, fps, task_index, ep_of_row, act_cols, st_cols,
                           ctx_rows[eps] if with_context else None)
    (root / "meta" / "stats.json").write_text(json.dumps(stats, indent=2))

    ep_path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    ep_path.parent.mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(episode_rows), ep_path)
    tasks_table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()),
                            "task": pa.array(tasks, pa.string())})
    tasks_table = tasks_table.replace_schema_metadata({b"pandas": _pandas_index_metadata(
        "task", [("task_index", "int64"), ("task", "unicode")])})
    pq.write_table(tasks_table, root / "meta" / "tasks.parquet")

    n_eps = len(segments)
    splits = {"train": f"0:{n_train}"}
    if n_train < n_eps:
        splits["val"] = f"{n_train}:{n_eps}"
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": None,
        "total_episodes": n_eps, "total_frames": n_frames, "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": DATA_FILE_MB,
        "video_files_size_in_mb": 200,
        "fps": int(fps) if float(fps).is_integer() else fps,
        "splits": splits, "data_path": DATA_PATH, "video_path": None,
        "features": features,
        "vpa": {"version": __version__, "index_sha256": index.index_sha256,
                "source": str(index.folder), "observations": observations}}
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    return info


def _png_column(images: np.ndarray) -> pa.Array:
    return pa.array([{"bytes": encode_png(np.ascontiguousarray(img)), "path": None}
                     for img in images], type=IMAGE_TYPE)


def _vectors(values: np.ndarray) -> pa.Array:
    v = np.nan_to_num(values.astype(np.float32), nan=0.0)
    return pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1)), v.shape[1])


def _episode_table(index: DatasetIndex, rows: np.ndarray, ep: int, start: int, task: int,
                   fps: float, acts: np.ndarray, sts: np.ndarray, has_action: np.ndarray,
                   with_context: bool, ctx_row: int, observations: bool) -> pa.Table:
    n = len(rows)
    cols: dict[str, pa.Array] = {KEY_IMAGE: _png_column(index.frames[rows])}
    if with_context:
        ctx = np.broadcast_to(index.context[ctx_row], (n, *index.image_shape))
        cols[KEY_CONTEXT] = _png_column(ctx)
    if sts.shape[1]:
        cols[KEY_STATE] = _vectors(sts[rows])
    if acts.shape[1]:
        cols[KEY_ACTION] = _vectors(np.where(has_action[rows, None], acts[rows], 0.0))
    frame_index = np.arange(n, dtype=np.int64)
    cols["timestamp"] = pa.array((frame_index / fps).astype(np.float32))
    cols["frame_index"] = pa.array(frame_index)
    cols["episode_index"] = pa.array(np.full(n, ep, dtype=np.int64))
    cols["index"] = pa.array(np.arange(start, start + n, dtype=np.int64))
    cols["task_index"] = pa.array(np.full(n, task, dtype=np.int64))
    cols["next.done"] = pa.array(frame_index == n - 1)
    if observations:
        cols[KEY_HAS_ACTION] = pa.array(has_action[rows])
    return pa.table(cols)


def _feature_stats(index: DatasetIndex, rows: np.ndarray, acts: np.ndarray, sts: np.ndarray,
                   has_action: np.ndarray, frame_index: np.ndarray, start: int, fps: float,
                   task_index: int | np.ndarray, episode_index: int | np.ndarray,
                   act_cols: list[str], st_cols: list[str],
                   context_rows: np.ndarray | None) -> dict[str, Any]:
    n = len(frame_index)
    out: dict[str, Any] = {KEY_IMAGE: _image_stats(index.frames, rows)}
    if context_rows is not None:
        out[KEY_CONTEXT] = _image_stats(index.context, context_rows)
    if st_cols:
        out[KEY_STATE] = _stats(np.nan_to_num(sts, nan=0.0))
    if act_cols:
        out[KEY_ACTION] = _stats(acts[has_action])
    out["timestamp"] = _stats((frame_index / fps)[:, None])
    out["frame_index"] = _stats(frame_index[:, None].astype(np.float64))
    out["episode_index"] = _stats(np.broadcast_to(np.asarray(episode_index, float),
                                                  (n,))[:, None])
    out["index"] = _stats(np.arange(start, start + n, dtype=np.float64)[:, None])
    out["task_index"] = _stats(np.broadcast_to(np.asarray(task_index, float), (n,))[:, None])
    return out
