"""A person manipulating the object in front of a camera → observation episodes.

    report = convert_video("rope_by_hand.mp4", spec, "datasets/rope")     # a file
    report = convert_video(0, spec, "datasets/rope")                      # camera 0, Ctrl-C ends

Frames are read with ``cv2.VideoCapture`` (any file or device OpenCV opens), checked to have
one size, preprocessed (``[preprocess]``) and cut into episodes by ``[episodes] max_frames``
(a frame count) or ``gap_s`` (a gap in the frame times). Frame times: a file's own timestamps
(or frame index / ``[video] fps``), so converting a file twice gives the same episodes and ids;
a camera's frames get the wall clock. Episodes are written whole, like every conversion
(:mod:`vpa.ingest.convert`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from vpa.constants import STREAM_OBSERVATION
from vpa.errors import ConvertError
from vpa.ingest.convert import (
    ConvertReport,
    EpisodeBuffer,
    EpisodeResult,
    episode_id,
    prepare_out,
    publish,
)
from vpa.ingest.convert_spec import ConvertSpec
from vpa.log.metadata import EpisodeFacts

Progress = Callable[[int], None]


def parse_source(text: str) -> str | int:
    """A CLI source: a device index (``0``, ``1``...) or a file path."""
    return int(text) if text.isdigit() else text


def convert_video(source: str | Path | int, spec: ConvertSpec, out: str | Path, *,
                  progress: Progress | None = None) -> ConvertReport:
    """Convert a video file or a camera into observation episodes in ``out``.

    Args:
        source: a video file, or a camera index.
        spec: the conversion spec (``[topics]`` and ``[sync]`` are not used).
        out: the dataset folder (created if missing).
        progress: called with the number of frames read since the last call.

    Returns:
        What was written and what was there already.

    Raises:
        ConvertError: the source does not open, has no frames, or its frames change size.
    """
    folder = prepare_out(out)
    return _VideoConversion(source, spec, folder, progress).run()


class _VideoConversion:
    def __init__(self, source: str | Path | int, spec: ConvertSpec, out: Path,
                 progress: Progress | None) -> None:
        self.camera = isinstance(source, int)
        self.source = source
        self.name = f"camera:{source}" if self.camera else f"video:{Path(str(source)).name}"
        self.spec, self.out, self.progress = spec, out, progress
        self.spec_text = spec.to_toml()
        self.spec_sha = spec.sha256
        self.report = ConvertReport(out=str(out), sources=[str(source)],
                                    min_frames=spec.episodes.min_frames)
        self.buf: EpisodeBuffer | None = None
        self.index = 0
        self.gap_ns = round(spec.episodes.gap_s * 1e9)

    def run(self) -> ConvertReport:
        cap = self._open()
        try:
            self._read(cap)
        except BaseException:
            if self.buf is not None:
                self.buf.close()
            raise
        finally:
            cap.release()
        self._end_episode()
        if not self.report.messages:
            raise ConvertError(f"{self.source}: no frames could be read (an empty or "
                               "unsupported video)")
        return self.report

    def _open(self) -> cv2.VideoCapture:
        if not self.camera and not Path(str(self.source)).is_file():
            raise ConvertError(f"{self.source}: no such video file (a camera is a number)")
        cap = cv2.VideoCapture(self.source if self.camera else str(self.source))
        if not cap.isOpened():
            what = "camera" if self.camera else "video file"
            raise ConvertError(f"{self.source}: cannot open the {what} with OpenCV (codec or "
                               "device not available)")
        return cap

    def _frame_time_ns(self, cap: cv2.VideoCapture, i: int) -> int:
        if self.camera:
            return time.time_ns()
        fps = self.spec.video.fps
        if fps > 0:
            return round(i * 1e9 / fps)
        pos_ms = cap.get(cv2.CAP_PROP_POS_MSEC)
        if pos_ms > 0 or i == 0:
            return round(pos_ms * 1e3) * 1000
        file_fps = cap.get(cv2.CAP_PROP_FPS)
        if file_fps > 0:
            return round(i * 1e9 / file_fps)
        raise ConvertError(f"{self.source}: the video has no timestamps or frame rate; set "
                           "[video] fps in the spec")

    def _read(self, cap: cv2.VideoCapture) -> None:
        spec, e = self.spec, self.spec.episodes
        shape: tuple[int, ...] | None = None
        i = 0
        try:
            while not spec.video.max_frames or i < spec.video.max_frames:
                ok, bgr = cap.read()
                if not ok:
                    break
                t = self._frame_time_ns(cap, i)
                i += 1
                self.report.messages += 1
                if self.progress is not None:
                    self.progress(1)
                if (i - 1) % e.stride:
                    continue
                img = _rgb(bgr)
                if shape is None:
                    shape = img.shape
                elif img.shape != shape:
                    raise ConvertError(f"{self.source}: frame {i - 1} is "
                                       f"{img.shape[1]}x{img.shape[0]}, earlier frames are "
                                       f"{shape[1]}x{shape[0]}; a video must have one size")
                try:
                    frame = spec.preprocess(img)
                except ConvertError as exc:
                    raise ConvertError(f"{self.source}: frame {i - 1}: {exc}") from exc
                buf = self.buf
                if buf is not None and ((self.gap_ns and t - buf.times_ns[-1] > self.gap_ns)
                                        or (e.max_frames and len(buf) >= e.max_frames)):
                    self._end_episode()
                    buf = None
                if buf is None:
                    buf = self.buf = EpisodeBuffer()
                buf.add_frame(t, frame)
        except KeyboardInterrupt:
            if not self.camera:
                raise
            self.report.interrupted = True  # a camera runs until stopped: keep what we have

    def _end_episode(self) -> None:
        buf, self.buf = self.buf, None
        if buf is None:
            return
        try:
            if len(buf) < self.spec.episodes.min_frames:
                self.report.too_short += 1
                return
            eid = episode_id("video", self.spec_sha, self.index, buf.digest())
            assert buf.shape is not None  # a buffer has at least one frame
            facts = EpisodeFacts(
                episode_id=eid, stream=STREAM_OBSERVATION, domain=self.spec.domain,
                source=self.name, spec_name=self.spec.name, spec_sha256=self.spec_sha,
                image_shape=buf.shape, created_ns=buf.times_ns[0],
                extra={"video": str(self.source), "episode_index": self.index,
                       "frame_time_ns": [buf.times_ns[0], buf.times_ns[-1]]})
            status = publish(self.out, facts, buf, self.spec_text)
            self.report.episodes.append(EpisodeResult(eid, len(buf), status))
            self.report.frames += len(buf)
            self.index += 1
        finally:
            buf.close()


def _rgb(frame: np.ndarray) -> np.ndarray:
    if frame.ndim == 2:
        return frame[:, :, None]
    if frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
