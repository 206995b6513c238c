"""A local LeRobot v3 dataset → episodes of a dataset folder.

    report = convert_lerobot("exports/pusht", ConvertSpec(domain="pusht"), "datasets/pusht",
                             image_key="observation.image")

Reads ``meta/info.json``, ``meta/episodes/*/*.parquet`` and the data parquet files directly
(pyarrow; no lerobot install needed). One LeRobot episode becomes one episode: the camera
``image_key`` (an ``image`` feature, PNG/JPEG bytes in the parquet, or a ``video`` feature,
decoded from its mp4 with OpenCV) as ``/observation/image``, ``action_key`` as the actions (the
action at frame t leads to frame t + 1 in both layouts), ``observation.state`` as the state and
an optional ``context_key`` camera's first frame as the context image. Frames go through the
spec's ``[preprocess]`` (by default: resized to 64×64 unless they are already) and are written
whole through :func:`vpa.ingest.convert.publish`, like every conversion: ids from content, a
rerun skips what is there. A ``vpa.has_action`` column (an export with observations) keeps the
frames without an action unlabelled.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vpa.constants import STREAM_LABELLED, STREAM_OBSERVATION
from vpa.errors import ConvertError
from vpa.export.lerobot import KEY_ACTION, KEY_HAS_ACTION, KEY_STATE
from vpa.ingest.convert import (
    ConvertReport,
    EpisodeBuffer,
    EpisodeResult,
    episode_id,
    prepare_out,
    publish,
)
from vpa.ingest.convert_spec import ConvertSpec
from vpa.ingest.ros_images import decode_compressed, from_cv2
from vpa.log.metadata import EpisodeFacts

Progress = Callable[[int], None]
CAMERA_DTYPES = ("image", "video")


def convert_lerobot(root: str | Path, spec: ConvertSpec, out: str | Path, *,
                    image_key: str | None = None, action_key: str | None = KEY_ACTION,
                    context_key: str | None = None,
                    progress: Progress | None = None) -> ConvertReport:
    """Convert the episodes of a local LeRobot v3 dataset into ``out``.

    Args:
        root: the dataset folder (``meta/info.json`` inside).
        spec: the conversion spec (``domain``, ``name``, ``[preprocess]``,
            ``[episodes] min_frames`` are used).
        out: the dataset folder to write (created if missing).
        image_key: the camera feature to use as the observation (None: the only camera
            besides ``context_key``).
        action_key: the action feature (None: observation episodes, no actions).
        context_key: a camera whose first frame of each episode is its context image.
        progress: called with the number of frames read since the last call.

    Returns:
        What was written and what was there already.

    Raises:
        ConvertError: not a LeRobot v3 dataset, a key that is not one of its features, or a
            frame that does not decode.
    """
    src = _Source(Path(root), image_key, action_key, context_key)
    folder = prepare_out(out)
    spec_text, spec_sha = spec.to_toml(), spec.sha256
    report = ConvertReport(out=str(folder), sources=[str(src.root)])
    for ep_index, frames, times_ns, actions, has, states, context in src.episodes():
        report.messages += len(frames)
        if progress is not None:
            progress(len(frames))
        if len(frames) < spec.episodes.min_frames:
            report.too_short += 1
            continue
        buf = EpisodeBuffer()
        try:
            for step, (t, img) in enumerate(zip(times_ns, frames, strict=True)):
                try:
                    buf.add_frame(t, spec.preprocess(img))
                except ConvertError as exc:
                    raise ConvertError(f"{src.root}: episode {ep_index} frame {step}: "
                                       f"{exc}") from exc
                if actions is not None and has[step]:
                    buf.actions[step] = (t, actions[step])
                if states is not None:
                    buf.states[step] = (t, states[step])
            if context is not None:
                buf.context = (times_ns[0], spec.preprocess(context))
            eid = episode_id("lerobot", spec_sha, ep_index, buf.digest())
            assert buf.shape is not None  # min_frames >= 1 frame was added
            labelled = actions is not None and bool(has.any())
            facts = EpisodeFacts(
                episode_id=eid, stream=STREAM_LABELLED if labelled else STREAM_OBSERVATION,
                domain=spec.domain, source=f"lerobot:{src.root.name}",
                spec_name=spec.name, spec_sha256=spec_sha,
                action_names=src.action_names if labelled else (),
                state_names=src.state_names if states is not None else (),
                image_shape=buf.shape, created_ns=int(times_ns[0]),
                extra={"lerobot": str(src.root), "episode_index": ep_index,
                       "image_key": src.image_key, "fps": src.fps})
            status = publish(folder, facts, buf, spec_text)
            report.episodes.append(EpisodeResult(eid, len(buf), status))
            report.frames += len(buf)
        finally:
            buf.close()
    if not report.messages:
        raise ConvertError(f"{src.root}: the dataset has no frames")
    return report


def _names(feature: dict[str, Any], prefix: str) -> tuple[str, ...]:
    """Names of a vector feature's entries (lerobot gives a list, a {group: list} dict, or
    none); ``<prefix><i>`` where missing or repeated."""
    width = int(feature["shape"][0])
    names = feature.get("names")
    if isinstance(names, dict):
        names = [n for group in names.values() for n in (group or [])]
    flat = [str(n) for n in names] if isinstance(names, list) else []
    if len(flat) != width or len(set(flat)) != width:
        flat = [f"{prefix}{i}" for i in range(width)]
    return tuple(flat)


class _Source:
    """One LeRobot v3 dataset folder, checked on open."""

    def __init__(self, root: Path, image_key: str | None, action_key: str | None,
                 context_key: str | None) -> None:
        self.root = root
        info_path = root / "meta" / "info.json"
        try:
            self.info = json.loads(info_path.read_text())
        except FileNotFoundError as exc:
            raise ConvertError(f"{root}: no meta/info.json; not a LeRobot dataset folder "
                               "(give the folder that holds meta/ and data/)") from exc
        except (OSError, json.JSONDecodeError) as exc:
            raise ConvertError(f"{info_path}: unreadable ({exc})") from exc
        version = str(self.info.get("codebase_version", ""))
        if not version.startswith("v3."):
            raise ConvertError(f"{info_path}: codebase_version {version!r}; only LeRobot v3 "
                               "datasets are read (convert older ones with lerobot's "
                               "convert_dataset_v21_to_v30)")
        feats: dict[str, Any] = self.info.get("features", {})
        self.features = feats
        self.fps = float(self.info.get("fps", 0) or 0)
        if self.fps <= 0:
            raise ConvertError(f"{info_path}: fps is {self.info.get('fps')!r}; it must be > 0")
        cameras = [k for k, f in feats.items() if f.get("dtype") in CAMERA_DTYPES]
        if context_key is not None and context_key not in cameras:
            raise ConvertError(f"{root}: context key {context_key!r} is not a camera; cameras "
                               f"are {cameras}")
        if image_key is None:
            left = [k for k in cameras if k != context_key]
            if len(left) != 1:
                raise ConvertError(f"{root}: {len(left)} cameras {left}; choose one with "
                                   "--image-key")
            image_key = left[0]
        elif image_key not in cameras:
            raise ConvertError(f"{root}: image key {image_key!r} is not a camera; cameras "
                               f"are {cameras}")
        if action_key is not None and action_key not in feats:
            vectors = [k for k, f in feats.items() if len(f.get("shape", ())) == 1
                       and f.get("dtype") in ("float32", "float64")]
            raise ConvertError(f"{root}: no feature {action_key!r}; numeric features are "
                               f"{vectors} (choose with --action-key, or --no-actions)")
        self.image_key, self.action_key, self.context_key = image_key, action_key, context_key
        self.action_names = _names(feats[action_key], "a") if action_key else ()
        self.state_key = KEY_STATE if KEY_STATE in feats else None
        self.state_names = _names(feats[KEY_STATE], "s") if self.state_key else ()
        files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
        if not files:
            raise ConvertError(f"{root}: no meta/episodes/*/*.parquet; the dataset is "
                               "incomplete")
        try:
            self.episode_rows = pa.concat_tables(
                [pq.read_table(f) for f in files], promote_options="permissive").to_pylist()
        except (OSError, pa.ArrowException) as exc:
            raise ConvertError(f"{root}: meta/episodes unreadable ({exc})") from exc
        self.episode_rows.sort(key=lambda r: int(r["episode_index"]))
        self._videos: dict[str, _VideoFrames] = {}

    def _columns(self) -> list[str]:
        cols = ["episode_index", "frame_index", "timestamp"]
        for key in (self.image_key, self.context_key):
            if key is not None and self.features[key]["dtype"] == "image":
                cols.append(key)
        for key in (self.action_key, self.state_key):
            if key is not None:
                cols.append(key)
        if KEY_HAS_ACTION in self.features and self.action_key == KEY_ACTION:
            cols.append(KEY_HAS_ACTION)
        return list(dict.fromkeys(cols))

    def episodes(self) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray | None,
                                         np.ndarray, np.ndarray | None, np.ndarray | None]]:
        """(episode index, frames (N, H, W, C) uint8 RGB, times ns, actions (N, A) or None,
        has-action (N,), states (N, S) or None, context image or None), episode by episode."""
        data_path = str(self.info.get("data_path", ""))
        by_file: dict[tuple[int, int], list[dict[str, Any]]] = {}
        for r in self.episode_rows:
            by_file.setdefault((int(r["data/chunk_index"]), int(r["data/file_index"])),
                               []).append(r)
        for (chunk, file), rows in sorted(by_file.items()):
            path = self.root / data_path.format(chunk_index=chunk, file_index=file)
            try:
                table = pq.read_table(path, columns=self._columns())
            except FileNotFoundError as exc:
                raise ConvertError(f"{path}: missing; meta/episodes names it") from exc
            except (OSError, pa.ArrowException, KeyError) as exc:
                raise ConvertError(f"{path}: unreadable or lacks the columns "
                                   f"{self._columns()} ({exc})") from exc
            ep_col = table.column("episode_index").to_numpy()
            for r in rows:
                e = int(r["episode_index"])
                sel = np.flatnonzero(ep_col == e)
                part = table.take(pa.array(sel))
                part = part.take(pa.array(np.argsort(part.column("frame_index").to_numpy(),
                                                     kind="stable")))
                yield self._episode(e, r, part)

    def _episode(self, e: int, row: dict[str, Any], part: pa.Table
                 ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray,
                            np.ndarray | None, np.ndarray | None]:
        n = part.num_rows
        if n == 0:
            raise ConvertError(f"{self.root}: episode {e} has no rows in its data file")
        frame_index = part.column("frame_index").to_numpy().astype(np.int64)
        frames = self._camera(self.image_key, e, row, part, frame_index)
        context = None
        if self.context_key is not None:
            context = self._camera(self.context_key, e, row, part, frame_index[:1])[0]
        ts = part.column("timestamp").to_numpy().astype(np.float64).reshape(-1)
        times_ns = np.round(ts * 1e9).astype(np.int64)
        actions = states = None
        has = np.zeros(n, dtype=bool)
        if self.action_key is not None:
            actions = _vectors(part, self.action_key)
            has = np.all(np.isfinite(actions), axis=1)
            if KEY_HAS_ACTION in part.column_names:
                has &= part.column(KEY_HAS_ACTION).to_numpy(zero_copy_only=False).astype(bool)
        if self.state_key is not None:
            states = _vectors(part, self.state_key)
        return e, frames, times_ns, actions, has, states, context

    def _camera(self, key: str, e: int, row: dict[str, Any], part: pa.Table,
                frame_index: np.ndarray) -> np.ndarray:
        """(len(frame_index), H, W, C) uint8 RGB of camera ``key``."""
        if self.features[key]["dtype"] == "image":
            values = part.column(key).to_pylist()[: len(frame_index)]
            return np.stack([_decode_image(v, f"{self.root}: episode {e} {key} frame {i}")
                             for i, v in enumerate(values)])
        video_path = str(self.info.get("video_path") or "")
        try:
            chunk = int(row[f"videos/{key}/chunk_index"])
            file = int(row[f"videos/{key}/file_index"])
            start_s = float(row[f"videos/{key}/from_timestamp"])
        except (KeyError, TypeError) as exc:
            raise ConvertError(f"{self.root}: meta/episodes lacks videos/{key}/... for "
                               f"episode {e}") from exc
        path = self.root / video_path.format(video_key=key, chunk_index=chunk, file_index=file)
        first = round(start_s * self.fps)
        return self._videos.setdefault(key, _VideoFrames()).read(path, first + frame_index)


def _vectors(part: pa.Table, key: str) -> np.ndarray:
    col = part.column(key).combine_chunks()
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
        return np.stack(col.to_numpy(zero_copy_only=False)).astype(np.float64)
    return col.to_numpy(zero_copy_only=False).astype(np.float64).reshape(-1, 1)


def _decode_image(value: Any, where: str) -> np.ndarray:
    data = value.get("bytes") if isinstance(value, dict) else None
    if not data:
        raise ConvertError(f"{where}: no image bytes (an image stored by path is not "
                           "supported; re-save the dataset with embedded images)")
    try:
        return decode_compressed("png/jpeg", data)
    except ConvertError as exc:
        raise ConvertError(f"{where}: {exc}") from exc


class _VideoFrames:
    """Frames of mp4 files by frame number, read forward (episodes of one file come in
    order, so each file is decoded once)."""

    def __init__(self) -> None:
        self._path: Path | None = None
        self._cap: cv2.VideoCapture | None = None
        self._pos = 0

    def read(self, path: Path, numbers: np.ndarray) -> np.ndarray:
        out = []
        img = None
        for k in numbers:
            if self._cap is None or path != self._path or k < self._pos:
                self._open(path)
            assert self._cap is not None
            while self._pos <= k:
                ok, img = self._cap.read()
                if not ok:
                    raise ConvertError(f"{path}: frame {int(k)} not found (the video ends "
                                       f"after {self._pos} frames, or its codec does not "
                                       "decode with OpenCV)")
                self._pos += 1
            assert img is not None  # the loop above read frame k
            out.append(from_cv2(img))
        return np.stack(out)

    def _open(self, path: Path) -> None:
        if self._cap is not None:
            self._cap.release()
        if not path.is_file():
            raise ConvertError(f"{path}: missing; meta/episodes names it")
        self._cap = cv2.VideoCapture(str(path))
        if not self._cap.isOpened():
            raise ConvertError(f"{path}: cannot open the video with OpenCV (codec not "
                               "available)")
        self._path, self._pos = path, 0
