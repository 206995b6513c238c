"""Helpers of the data tests: real bags written with rosbags' writers, real videos written with
cv2.VideoWriter.

    bag = make_bag(tmp_path / "b", storage="mcap", encoding="bgr8", actions=True)
    bag.path, bag.frames (the RGB pixels published), bag.times_ns, bag.actions

Everything is a pure function of the arguments, so tests can recompute what to expect.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

T0_NS = 1_600_000_000_000_000_000
PERIOD_NS = 100_000_000  # 10 Hz frames
IMAGE_TOPIC = "/camera/image"
ACTION_TOPIC = "/poke"
RESET_TOPIC = "/reset"
STORAGES = ("ros1", "sqlite3", "mcap", "mcap-file", "db3-file")
ENCODINGS = ("rgb8", "bgr8", "mono8", "rgba8", "mono16", "compressed")


def scene(i: int, width: int = 80, height: int = 60, channels: int = 3) -> np.ndarray:
    """The RGB (or mono) uint8 image published at frame ``i``: a gradient and a square."""
    y, x = np.mgrid[0:height, 0:width]
    base = ((x * 3 + y * 2 + i * 5) % 200).astype(np.uint8)
    img = np.stack([base, (base // 2 + 40).astype(np.uint8), (255 - base).astype(np.uint8)],
                   axis=2)
    x0 = 5 + (i * 7) % max(1, width - 20)
    img[20:35, x0 : x0 + 15] = (250, 20, 20)
    if channels == 1:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)[:, :, None]
    return img


@dataclass
class Bag:
    """A bag written by :func:`make_bag` and what it holds."""

    path: Path
    frames: list[np.ndarray]  # RGB or (H, W, 1) mono, as published
    times_ns: list[int]
    action_times_ns: list[int] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    encoding: str = "rgb8"


def _store(ros1: bool) -> Typestore:
    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def _header(store: Typestore, ros1: bool, t: int, seq: int) -> Any:
    stamp = store.types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
    if ros1:
        return store.types["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id="cam")
    return store.types["std_msgs/msg/Header"](stamp=stamp, frame_id="cam")


def image_msg(store: Typestore, ros1: bool, img: np.ndarray, encoding: str, t: int,
              seq: int) -> tuple[str, object]:
    """(msgtype, message) publishing the RGB/mono ``img`` with ``encoding``."""
    header = _header(store, ros1, t, seq)
    if encoding == "compressed":
        ok, buf = cv2.imencode(".png", img[:, :, ::-1] if img.shape[2] == 3 else img)
        assert ok
        return "sensor_msgs/msg/CompressedImage", store.types[
            "sensor_msgs/msg/CompressedImage"](header=header, format="png",
                                                data=buf.ravel())
    if encoding == "compressed-jpeg":
        ok, buf = cv2.imencode(".jpg", img[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
        assert ok
        return "sensor_msgs/msg/CompressedImage", store.types[
            "sensor_msgs/msg/CompressedImage"](header=header, format="jpeg",
                                                data=buf.ravel())
    h, w = img.shape[:2]
    if encoding == "rgb8":
        data = img
    elif encoding == "bgr8":
        data = img[:, :, ::-1]
    elif encoding == "rgba8":
        data = np.concatenate([img, np.full((h, w, 1), 255, np.uint8)], axis=2)
    elif encoding == "mono8":
        data = img[:, :, :1]
    elif encoding == "mono16":
        data = (img[:, :, 0].astype(np.uint16) << 8 | 0x7F).astype("<u2").view(np.uint8)
    else:
        raise ValueError(encoding)
    data = np.ascontiguousarray(data).reshape(h, -1)
    return "sensor_msgs/msg/Image", store.types["sensor_msgs/msg/Image"](
        header=header, height=h, width=w, encoding=encoding, is_bigendian=0,
        step=data.shape[1], data=data.ravel())


class _AnyWriter:
    """A rosbags writer of one of :data:`STORAGES`, keyed by topic."""

    def __init__(self, path: Path, storage: str) -> None:
        self.ros1 = storage == "ros1"
        self.store = _store(self.ros1)
        if self.ros1:
            self.w: Writer1 | Writer2 = Writer1(path)
        else:
            plugin = StoragePlugin.SQLITE3 if storage in ("sqlite3", "db3-file") else \
                StoragePlugin.MCAP
            self.w = Writer2(path, version=9, storage_plugin=plugin)
        self.w.open()
        self.conns: dict[str, object] = {}

    def write(self, topic: str, msgtype: str, msg: object, t: int) -> None:
        if topic not in self.conns:
            self.conns[topic] = self.w.add_connection(topic, msgtype, typestore=self.store)
        raw = (self.store.serialize_ros1(msg, msgtype) if self.ros1
               else self.store.serialize_cdr(msg, msgtype))
        self.w.write(self.conns[topic], t, raw)  # type: ignore[arg-type]

    def close(self) -> None:
        self.w.close()


def make_bag(path: Path, *, storage: str = "mcap", encoding: str = "rgb8", frames: int = 6,
             actions: bool = False, action_type: str = "float32", action_lag_ns: int = 0,
             width: int = 80, height: int = 60, channels: int = 3,
             resets_before: Sequence[int] = (), gap_before: Sequence[int] = (),
             size_change_at: int = -1, extra_topics: bool = False) -> Bag:
    """Write a bag of ``frames`` images (10 Hz) and, with ``actions``, one action after each
    frame but the last (``action_lag_ns`` after it; action i is ``[0.1 i, -0.2 i]``).

    Args:
        storage: one of :data:`STORAGES` (``*-file``: the single storage file is returned).
        encoding: one of :data:`ENCODINGS` or ``compressed-jpeg``.
        action_type: ``float32``/``float64`` (MultiArray) or ``twist``.
        resets_before: frame indices preceded by a message on ``/reset``.
        gap_before: frame indices preceded by a 5 s gap.
        size_change_at: from this frame on, images are 4 px narrower.
        extra_topics: add an unrelated ``/chatter`` (std_msgs/String) topic.
    """
    bag_path = path.with_suffix(".bag") if storage == "ros1" else path
    w = _AnyWriter(bag_path, storage)
    out = Bag(bag_path, [], [], encoding=encoding)
    t = T0_NS
    for i in range(frames):
        if i in gap_before:
            t += 5_000_000_000
        if i in resets_before:
            w.write(RESET_TOPIC, "std_msgs/msg/Empty", w.store.types["std_msgs/msg/Empty"](),
                    t - PERIOD_NS // 2)
        ww = width - 4 if 0 <= size_change_at <= i else width
        img = scene(i, ww, height, channels)
        msgtype, msg = image_msg(w.store, w.ros1, img, encoding, t, i)
        w.write(IMAGE_TOPIC, msgtype, msg, t)
        if extra_topics:
            w.write("/chatter", "std_msgs/msg/String",
                    w.store.types["std_msgs/msg/String"](data=f"hi {i}"), t + 1)
        out.frames.append(img)
        out.times_ns.append(t)
        if actions and i < frames - 1:
            ta = t + action_lag_ns
            value = np.array([0.1 * i, -0.2 * i])
            if action_type == "twist":
                v3 = w.store.types["geometry_msgs/msg/Vector3"]
                amsg: object = w.store.types["geometry_msgs/msg/Twist"](
                    linear=v3(x=value[0], y=value[1], z=0.0), angular=v3(x=0.0, y=0.0, z=0.5))
                atype = "geometry_msgs/msg/Twist"
            else:
                bits = "32" if action_type == "float32" else "64"
                layout = w.store.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
                amsg = w.store.types[f"std_msgs/msg/Float{bits}MultiArray"](
                    layout=layout, data=value.astype(f"float{bits}"))
                atype = f"std_msgs/msg/Float{bits}MultiArray"
            w.write(ACTION_TOPIC, atype, amsg, ta)
            out.action_times_ns.append(ta)
            out.actions.append(value)
        t += PERIOD_NS
    w.close()
    if storage == "mcap-file":
        out.path = bag_path / f"{bag_path.name}.mcap"
    elif storage == "db3-file":
        out.path = bag_path / f"{bag_path.name}.db3"
    return out


def write_video(path: Path, frames: int, width: int = 80, height: int = 60,
                fps: float = 10.0) -> list[np.ndarray]:
    """An MJPG .avi of ``scene(i)`` frames; returns the RGB frames written."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, (width, height))
    assert w.isOpened()
    out = []
    for i in range(frames):
        img = scene(i, width, height)
        w.write(np.ascontiguousarray(img[:, :, ::-1]))
        out.append(img)
    w.release()
    return out


def files_of(folder: Path) -> list[str]:
    """Names of the files directly in ``folder``, sorted (to check what a run left)."""
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []
