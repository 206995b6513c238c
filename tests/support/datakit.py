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
STORAGES = ("ros1", "sqlite3", "mcap", "mcap-file", "db3-file", "dashing-db3")
"""``dashing-db3``: a ROS 2 sqlite3 file of the Dashing era: no metadata.yaml, no message
definitions, types spelled ``pkg/Type``."""
ENCODINGS = ("rgb8", "bgr8", "mono8", "rgba8", "mono16", "compressed")
ALL_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", "mono16", "16UC1", "32FC1",
                 "bayer_rggb8", "bayer_bggr8", "bayer_gbrg8", "bayer_grbg8", "compressed",
                 "compressed-jpeg", "compressed-depth16", "compressed-depth32")
"""Every image encoding :func:`make_bag` writes (``compressed``: PNG)."""
ACTION_TYPES = ("float32", "float64", "twist", "twist_stamped", "joint_state", "pose_stamped",
                "point")
DEPTH_MAX_M = 4.0
BAYER = {"bayer_rggb8": "RGGB", "bayer_bggr8": "BGGR", "bayer_gbrg8": "GBRG",
         "bayer_grbg8": "GRBG"}


def depth_scene(i: int, width: int = 80, height: int = 60) -> np.ndarray:
    """The depth (m, float32) published at frame ``i``: a slope from 0.5 m to 3.5 m, a box at
    1 m, a hole (0: unknown) in a corner."""
    y, x = np.mgrid[0:height, 0:width]
    d = 0.5 + 3.0 * (x + y + i) / (width + height + i)
    x0 = 5 + (i * 7) % max(1, width - 20)
    d[20:35, x0 : x0 + 15] = 1.0
    d[:4, :4] = 0.0
    return d.astype(np.float32)


def depth_to_mono(depth_m: np.ndarray, depth_max_m: float = DEPTH_MAX_M) -> np.ndarray:
    """What depth looks like converted: 0 m → 0, ``depth_max_m`` → 255, unknown → 0."""
    out = np.zeros(depth_m.shape, np.uint8)
    known = np.isfinite(depth_m) & (depth_m > 0)
    out[known] = np.minimum(np.floor(depth_m[known] / depth_max_m * 255 + 0.5), 255)
    return out[:, :, None]


def mosaic(img: np.ndarray, pattern: str) -> np.ndarray:
    """The Bayer mosaic (H, W) a ``pattern`` (RGGB, ...) sensor records of an RGB image."""
    out = np.zeros(img.shape[:2], np.uint8)
    for k, colour in enumerate(pattern):
        dy, dx = divmod(k, 2)
        out[dy::2, dx::2] = img[dy::2, dx::2, "RGB".index(colour)]
    return out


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
    frames: list[np.ndarray]  # what the converter should make of each image: RGB or mono
    times_ns: list[int]
    action_times_ns: list[int] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    encoding: str = "rgb8"
    sources: list[np.ndarray] = field(default_factory=list)  # the published scene (RGB / m)


def _store(ros1: bool) -> Typestore:
    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def _header(store: Typestore, ros1: bool, t: int, seq: int) -> Any:
    stamp = store.types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
    if ros1:
        return store.types["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id="cam")
    return store.types["std_msgs/msg/Header"](stamp=stamp, frame_id="cam")


def _compressed_depth(depth_m: np.ndarray, encoding: str) -> bytes:
    """image_transport's compressedDepth bytes (12-byte header, 16-bit PNG) of a depth map."""
    if encoding == "16UC1":
        pix = np.round(depth_m * 1000).astype(np.uint16)
        header = np.array([0], "<i4").tobytes() + np.zeros(2, "<f4").tobytes()
    else:  # quantised inverse depth, as image_transport writes 32FC1
        quant_a, quant_b = 100.0, 10.0
        inv = np.where(depth_m > 0, quant_a / np.maximum(depth_m, 1e-6) + quant_b, 0)
        pix = np.round(inv).astype(np.uint16)
        header = np.array([0], "<i4").tobytes() + np.array([quant_a, quant_b], "<f4").tobytes()
    ok, png = cv2.imencode(".png", pix)
    assert ok
    return header + png.tobytes()


def decoded_compressed_depth(depth_m: np.ndarray, encoding: str) -> np.ndarray:
    """The depth (m) a reader recovers from :func:`_compressed_depth` (it quantises)."""
    if encoding == "16UC1":
        return np.round(depth_m * 1000).astype(np.uint16).astype(np.float32) / 1000
    inv = np.round(np.where(depth_m > 0, 100.0 / np.maximum(depth_m, 1e-6) + 10.0, 0))
    inv = inv.astype(np.float32)
    with np.errstate(divide="ignore"):
        return np.where(inv > 0, np.float32(100.0) / (inv - np.float32(10.0)), 0).astype(
            np.float32)


def expected_image(i: int, encoding: str, width: int = 80, height: int = 60,
                   channels: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(source, what the converter should decode) of frame ``i`` in ``encoding``: the source
    is the RGB/mono scene, or the depth in metres for depth encodings."""
    if encoding in ("16UC1", "32FC1", "compressed-depth16", "compressed-depth32"):
        d = depth_scene(i, width, height)
        if encoding == "16UC1":
            d = np.round(d * 1000).astype(np.uint16).astype(np.float32) / 1000
            return d, depth_to_mono(d)
        if encoding.startswith("compressed-depth"):
            return d, depth_to_mono(decoded_compressed_depth(
                d, "16UC1" if encoding.endswith("16") else "32FC1"))
        return d, depth_to_mono(d)
    img = scene(i, width, height, channels)
    if encoding in ("mono8", "mono16"):
        return img, img[:, :, :1]
    if encoding in BAYER:
        return img, cv2.cvtColor(mosaic(img, BAYER[encoding]), getattr(
            cv2, f"COLOR_Bayer{BAYER[encoding]}2RGB"))
    if encoding == "compressed-jpeg":  # lossy: what a decoder makes of the published bytes
        return img, cv2.imdecode(_jpeg(img), cv2.IMREAD_COLOR)[:, :, ::-1]
    return img, img


def _jpeg(img: np.ndarray) -> np.ndarray:
    ok, buf = cv2.imencode(".jpg", img[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    return buf


def image_msg(store: Typestore, ros1: bool, img: np.ndarray, encoding: str, t: int,
              seq: int) -> tuple[str, object]:
    """(msgtype, message) publishing the RGB/mono ``img`` (depth in metres for the depth
    encodings) with ``encoding``."""
    header = _header(store, ros1, t, seq)
    if encoding.startswith("compressed-depth"):
        depth = "16UC1" if encoding.endswith("16") else "32FC1"
        data = np.frombuffer(_compressed_depth(img, depth), np.uint8)
        return "sensor_msgs/msg/CompressedImage", store.types[
            "sensor_msgs/msg/CompressedImage"](header=header,
                                                format=f"{depth}; compressedDepth png",
                                                data=data)
    if encoding == "compressed":
        ok, buf = cv2.imencode(".png", img[:, :, ::-1] if img.shape[2] == 3 else img)
        assert ok
        return "sensor_msgs/msg/CompressedImage", store.types[
            "sensor_msgs/msg/CompressedImage"](header=header, format="png",
                                                data=buf.ravel())
    if encoding == "compressed-jpeg":
        buf = _jpeg(img)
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
    elif encoding == "bgra8":
        data = np.concatenate([img[:, :, ::-1], np.full((h, w, 1), 255, np.uint8)], axis=2)
    elif encoding == "16UC1":
        data = np.round(img * 1000).astype("<u2").view(np.uint8)
    elif encoding == "32FC1":
        data = img.astype("<f4").view(np.uint8)
    elif encoding in BAYER:
        data = mosaic(img, BAYER[encoding])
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


class _DashingWriter:
    """A ROS 2 sqlite3 file as Dashing wrote it: two tables, types spelled ``pkg/Type``."""

    def __init__(self, path: Path) -> None:
        import sqlite3

        self.db = sqlite3.connect(path)
        self.db.execute("CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,"
                        "type TEXT NOT NULL,serialization_format TEXT NOT NULL)")
        self.db.execute("CREATE TABLE messages(id INTEGER PRIMARY KEY,topic_id INTEGER NOT "
                        "NULL,timestamp INTEGER NOT NULL, data BLOB NOT NULL)")

    def open(self) -> None:
        pass

    def add_connection(self, topic: str, msgtype: str, typestore: Typestore) -> int:
        old = msgtype.replace("/msg/", "/")
        cur = self.db.execute("INSERT INTO topics(name, type, serialization_format) VALUES "
                              "(?, ?, 'cdr')", (topic, old))
        return int(cur.lastrowid or 0)

    def write(self, conn: int, t: int, raw: Any) -> None:
        self.db.execute("INSERT INTO messages(topic_id, timestamp, data) VALUES (?, ?, ?)",
                        (conn, t, bytes(raw)))

    def close(self) -> None:
        self.db.commit()
        self.db.close()


class _AnyWriter:
    """A rosbags writer of one of :data:`STORAGES`, keyed by topic."""

    def __init__(self, path: Path, storage: str) -> None:
        self.ros1 = storage == "ros1"
        self.store = _store(self.ros1)
        self.w: Any
        if storage == "dashing-db3":
            self.w = _DashingWriter(path)
        elif self.ros1:
            self.w = Writer1(path)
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
        self.w.write(self.conns[topic], t, raw)

    def close(self) -> None:
        self.w.close()


def action_msg(store: Typestore, ros1: bool, action_type: str, i: int, t: int
               ) -> tuple[str, object, np.ndarray]:
    """(msgtype, message, the numbers it carries) of action ``i`` of ``action_type``: the
    values ``[0.1 i, -0.2 i]`` (a pose: position ``(0.1 i, -0.2 i, 0)``, turned ``0.1 i`` rad
    about z)."""
    T = store.types
    value = np.array([0.1 * i, -0.2 * i])
    v3 = T["geometry_msgs/msg/Vector3"]
    if action_type in ("twist", "twist_stamped"):
        twist = T["geometry_msgs/msg/Twist"](linear=v3(x=value[0], y=value[1], z=0.0),
                                              angular=v3(x=0.0, y=0.0, z=0.5))
        if action_type == "twist":
            return "geometry_msgs/msg/Twist", twist, np.array([*value, 0, 0, 0, 0.5])
        return "geometry_msgs/msg/TwistStamped", T["geometry_msgs/msg/TwistStamped"](
            header=_header(store, ros1, t, i), twist=twist), np.array([*value, 0, 0, 0, 0.5])
    if action_type == "joint_state":
        pos = value
        vel = np.array([1.0 * i, 2.0 * i])
        return "sensor_msgs/msg/JointState", T["sensor_msgs/msg/JointState"](
            header=_header(store, ros1, t, i), name=["shoulder", "elbow"], position=pos,
            velocity=vel, effort=np.zeros(0)), np.concatenate([pos, vel])
    if action_type in ("point", "pose_stamped"):
        point = T["geometry_msgs/msg/Point"](x=value[0], y=value[1], z=0.0)
        if action_type == "point":
            return "geometry_msgs/msg/Point", point, np.array([*value, 0.0])
        yaw = 0.1 * i
        q = np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
        quat = T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])
        pose = T["geometry_msgs/msg/Pose"](position=point, orientation=quat)
        return "geometry_msgs/msg/PoseStamped", T["geometry_msgs/msg/PoseStamped"](
            header=_header(store, ros1, t, i), pose=pose), np.array([*value, 0.0, *q])
    bits = "32" if action_type == "float32" else "64"
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    return f"std_msgs/msg/Float{bits}MultiArray", T[f"std_msgs/msg/Float{bits}MultiArray"](
        layout=layout, data=value.astype(f"float{bits}")), value


def make_bag(path: Path, *, storage: str = "mcap", encoding: str = "rgb8", frames: int = 6,
             actions: bool = False, action_type: str = "float32", action_lag_ns: int = 0,
             width: int = 80, height: int = 60, channels: int = 3,
             resets_before: Sequence[int] = (), gap_before: Sequence[int] = (),
             size_change_at: int = -1, extra_topics: bool = False) -> Bag:
    """Write a bag of ``frames`` images (10 Hz) and, with ``actions``, one action after each
    frame but the last (``action_lag_ns`` after it; see :func:`action_msg`; a pose stream has
    one after the last frame too).

    Args:
        storage: one of :data:`STORAGES` (``*-file``: the single storage file is returned).
        encoding: one of :data:`ALL_ENCODINGS`.
        action_type: one of :data:`ACTION_TYPES`.
        resets_before: frame indices preceded by a message on ``/reset``.
        gap_before: frame indices preceded by a 5 s gap.
        size_change_at: from this frame on, images are 4 px narrower.
        extra_topics: add an unrelated ``/chatter`` (std_msgs/String) topic.
    """
    suffix = {"ros1": ".bag", "dashing-db3": ".db3"}.get(storage)
    bag_path = path.with_suffix(suffix) if suffix else path
    w = _AnyWriter(bag_path, storage)
    out = Bag(bag_path, [], [], encoding=encoding)
    t = T0_NS
    n_actions = frames if action_type == "pose_stamped" else frames - 1
    for i in range(frames):
        if i in gap_before:
            t += 5_000_000_000
        if i in resets_before:
            w.write(RESET_TOPIC, "std_msgs/msg/Empty", w.store.types["std_msgs/msg/Empty"](),
                    t - PERIOD_NS // 2)
        ww = width - 4 if 0 <= size_change_at <= i else width
        src, want = expected_image(i, encoding, ww, height, channels)
        msgtype, msg = image_msg(w.store, w.ros1, src, encoding, t, i)
        w.write(IMAGE_TOPIC, msgtype, msg, t)
        if extra_topics:
            w.write("/chatter", "std_msgs/msg/String",
                    w.store.types["std_msgs/msg/String"](data=f"hi {i}"), t + 1)
        out.frames.append(want)
        out.sources.append(src)
        out.times_ns.append(t)
        if actions and i < n_actions:
            ta = t + action_lag_ns
            atype, amsg, value = action_msg(w.store, w.ros1, action_type, i, ta)
            w.write(ACTION_TOPIC, atype, amsg, ta)
            out.action_times_ns.append(ta)
            out.actions.append(value[:2] if action_type in ("float32", "float64") else value)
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


# --- MCAP files of Foxglove schemas (protobuf, JSON) ---------------------------------------------

FOXGLOVE_ENCODINGS = ("rgb8", "bgr8", "mono8", "16UC1", "compressed", "compressed-jpeg")
"""What :func:`make_foxglove_mcap` writes: ``foxglove.RawImage`` in an encoding, or
``foxglove.CompressedImage`` (PNG, JPEG)."""

_FOXGLOVE_FIELDS = {  # Foxglove's schemas (foxglove/schemas): field, number, protobuf type
    "CompressedImage": (("timestamp", 1, "timestamp"), ("frame_id", 4, "string"),
                        ("data", 2, "bytes"), ("format", 3, "string")),
    "RawImage": (("timestamp", 1, "timestamp"), ("frame_id", 7, "string"),
                 ("width", 2, "fixed32"), ("height", 3, "fixed32"), ("encoding", 4, "string"),
                 ("step", 5, "fixed32"), ("data", 6, "bytes")),
}


def foxglove_descriptor(name: str) -> bytes:
    """The serialised ``FileDescriptorSet`` of ``foxglove.<name>``, as Foxglove writes it in
    an MCAP schema."""
    from google.protobuf import descriptor_pb2, timestamp_pb2

    fds = descriptor_pb2.FileDescriptorSet()
    ts = fds.file.add()
    timestamp_pb2.DESCRIPTOR.CopyToProto(ts)
    fd = fds.file.add(name=f"foxglove/{name}.proto", package="foxglove", syntax="proto3",
                      dependency=["google/protobuf/timestamp.proto"])
    msg = fd.message_type.add(name=name)
    F = descriptor_pb2.FieldDescriptorProto
    kinds = {"string": F.TYPE_STRING, "bytes": F.TYPE_BYTES, "fixed32": F.TYPE_FIXED32}
    for field_name, number, kind in _FOXGLOVE_FIELDS[name]:
        if kind == "timestamp":
            msg.field.add(name=field_name, number=number, type=F.TYPE_MESSAGE,
                          type_name=".google.protobuf.Timestamp", label=F.LABEL_OPTIONAL)
        else:
            msg.field.add(name=field_name, number=number, type=kinds[kind],
                          label=F.LABEL_OPTIONAL)
    return fds.SerializeToString()


def _foxglove_fields(img: np.ndarray, encoding: str, t: int) -> tuple[str, dict[str, Any]]:
    stamp = {"sec": t // 10**9, "nsec": t % 10**9}
    if encoding.startswith("compressed"):
        if encoding == "compressed-jpeg":
            fmt, buf = "jpeg", _jpeg(img)
        else:
            ok, buf = cv2.imencode(".png", img[:, :, ::-1])
            fmt = "png"
            assert ok
        return "CompressedImage", {"timestamp": stamp, "frame_id": "cam", "format": fmt,
                                   "data": buf.tobytes()}
    h, w = img.shape[:2]
    if encoding == "16UC1":
        data = np.round(img * 1000).astype("<u2").view(np.uint8)
    else:
        data = {"rgb8": img, "bgr8": img[:, :, ::-1], "mono8": img[:, :, :1]}[encoding]
    data = np.ascontiguousarray(data).reshape(h, -1)
    return "RawImage", {"timestamp": stamp, "frame_id": "cam", "width": w, "height": h,
                        "encoding": encoding, "step": data.shape[1], "data": data.tobytes()}


def make_foxglove_mcap(path: Path, *, message_encoding: str = "protobuf",
                       encoding: str = "compressed", frames: int = 4, width: int = 80,
                       height: int = 60, compressed_chunks: bool = True,
                       actions: bool = False) -> Bag:
    """An MCAP file (no ROS) of ``frames`` Foxglove images on :data:`IMAGE_TOPIC`, in
    ``protobuf`` or ``json`` (schema ``jsonschema``, bytes as base64), as Foxglove writes
    them.

    Args:
        encoding: one of :data:`FOXGLOVE_ENCODINGS`.
        compressed_chunks: zstd chunks (else uncompressed: the messages' bytes are in the
            file as they are).
        actions: also a ROS 2 ``geometry_msgs/msg/Twist`` channel (CDR, ``ros2msg`` schema)
            on :data:`ACTION_TOPIC`, 30 ms after each frame but the last.
    """
    import base64
    import json

    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.writer import CompressionType, Writer

    path = path.with_suffix(".mcap")
    out = Bag(path, [], [], encoding=encoding)
    name = "CompressedImage" if encoding.startswith("compressed") else "RawImage"
    with path.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD if compressed_chunks
                   else CompressionType.NONE)
        w.start(profile="", library="vpa-tests")
        if message_encoding == "protobuf":
            schema = foxglove_descriptor(name)
            pool = descriptor_pool.DescriptorPool()
            for fd in descriptor_pb2.FileDescriptorSet.FromString(schema).file:
                pool.Add(fd)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(f"foxglove.{name}"))
            sid = w.register_schema(f"foxglove.{name}", "protobuf", schema)
        else:
            props = {f: {"type": "object" if k == "timestamp" else
                         "integer" if k == "fixed32" else "string"}
                     for f, _, k in _FOXGLOVE_FIELDS[name]}
            props["data"]["contentEncoding"] = "base64"
            schema = json.dumps({"title": f"foxglove.{name}", "type": "object",
                                 "properties": props}).encode()
            sid = w.register_schema(f"foxglove.{name}", "jsonschema", schema)
        cid = w.register_channel(IMAGE_TOPIC, message_encoding, sid)
        store = _store(False)
        if actions:
            text, _ = store.generate_msgdef("geometry_msgs/msg/Twist", ros_version=2)
            tid = w.register_schema("geometry_msgs/msg/Twist", "ros2msg", text.encode())
            aid = w.register_channel(ACTION_TOPIC, "cdr", tid)
        for i in range(frames):
            t = T0_NS + i * PERIOD_NS
            src, want = expected_image(i, encoding, width, height)
            _, fields = _foxglove_fields(src, encoding, t)
            if message_encoding == "protobuf":
                stamp = fields.pop("timestamp")
                msg = cls(**fields)
                msg.timestamp.seconds, msg.timestamp.nanos = stamp["sec"], stamp["nsec"]
                data = msg.SerializeToString()
            else:
                fields["data"] = base64.b64encode(fields["data"]).decode()
                data = json.dumps(fields).encode()
            w.add_message(cid, log_time=t, data=data, publish_time=t)
            if actions and i < frames - 1:
                ta = t + 30_000_000
                atype, amsg, value = action_msg(store, False, "twist", i, ta)
                w.add_message(aid, log_time=ta, data=bytes(store.serialize_cdr(amsg, atype)),
                              publish_time=ta)
                out.action_times_ns.append(ta)
                out.actions.append(value)
            out.frames.append(want)
            out.sources.append(src)
            out.times_ns.append(t)
        w.finish()
    return out
