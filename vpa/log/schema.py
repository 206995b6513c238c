"""Message types of an episode and their CDR encoding (the container-agnostic layer).

Observations are ``sensor_msgs/msg/CompressedImage`` (PNG) so that Rerun, Foxglove and
``ros2 bag play`` show them; everything else is a small ``vpa_msgs`` type whose ``.msg``
definition is embedded in every file (MCAP schema, encoding ``ros2msg``).

Every message carries its ``step``: our own types in a field, images in the MCAP record's
``sequence`` (a ROS header has no room for it). Images are encoded by hand because this is
the hot path of recording; :func:`encode_image_msg` is tested byte-for-byte against
``rosbags``' ``serialize_cdr``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import cache, lru_cache
from typing import Any

import cv2
import numpy as np
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg
from rosbags.typesys.store import Typestore

from vpa.constants import (
    IMAGE_FRAME_ID,
    TOPIC_ACTION,
    TOPIC_CONTEXT,
    TOPIC_EVENT,
    TOPIC_GOAL_IMAGE,
    TOPIC_IMAGE,
    TOPIC_PLAN_IMAGE,
    TOPIC_PLAN_LATENT,
    TOPIC_PLAN_SCORE,
    TOPIC_STATE,
)
from vpa.errors import LogReadError, LogWriteError

IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
ACTION_TYPE = "vpa_msgs/msg/Action"
STATE_TYPE = "vpa_msgs/msg/State"
EVENT_TYPE = "vpa_msgs/msg/Event"
PLAN_LATENT_TYPE = "vpa_msgs/msg/PlanLatent"
PLAN_SCORE_TYPE = "vpa_msgs/msg/PlanScore"

# Definitions of our own types, in ROS 2 .msg syntax.
VPA_MSG_DEFS: dict[str, str] = {
    ACTION_TYPE: "uint32 step\nfloat64[] data\n",
    STATE_TYPE: "uint32 step\nfloat64[] data\n",
    # kind: a short word (reset, success, replan, note...); detail: JSON text.
    EVENT_TYPE: "uint32 step\nstring kind\nstring detail\n",
    # One waypoint of one plan: plan id, index along the plan, latent vector.
    PLAN_LATENT_TYPE: "uint32 step\nuint32 plan\nuint32 index\nfloat32[] data\n",
    PLAN_SCORE_TYPE: "uint32 step\nuint32 plan\nstring name\nfloat64 value\n",
}

# The message type of every topic of the episode format.
TOPIC_TYPES: dict[str, str] = {
    TOPIC_IMAGE: IMAGE_TYPE,
    TOPIC_CONTEXT: IMAGE_TYPE,
    TOPIC_GOAL_IMAGE: IMAGE_TYPE,
    TOPIC_PLAN_IMAGE: IMAGE_TYPE,
    TOPIC_ACTION: ACTION_TYPE,
    TOPIC_STATE: STATE_TYPE,
    TOPIC_EVENT: EVENT_TYPE,
    TOPIC_PLAN_LATENT: PLAN_LATENT_TYPE,
    TOPIC_PLAN_SCORE: PLAN_SCORE_TYPE,
}


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The ROS 2 Humble type store with the ``vpa_msgs`` types registered."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in VPA_MSG_DEFS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


@cache
def schema_text(msgtype: str) -> bytes:
    """The ``ros2msg`` schema of ``msgtype`` with its dependencies, as MCAP stores it."""
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    return text.encode()


# --- images: hand-written CDR (little endian) ------------------------------------------------

_CDR_HEADER = b"\x00\x01\x00\x00"


def _pad(n: int) -> bytes:
    return b"\x00" * (-n % 4)


# zlib level 1 and the fixed "up" row filter: 2-4x faster to encode than libpng's adaptive
# filters for a few percent more bytes; still plain lossless PNG.
_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]


def encode_png(image: np.ndarray) -> bytes:
    """PNG-encode a uint8 image of shape (H, W), (H, W, 1) or (H, W, 3) (RGB order)."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise LogWriteError(
            f"image must be a uint8 numpy array, got {type(image).__name__} "
            f"{getattr(image, 'dtype', '')}; convert with np.asarray(img, dtype=np.uint8)"
        )
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)  # OpenCV writes BGR
    elif image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    elif image.ndim != 2:
        raise LogWriteError(f"image shape {image.shape} is not (H, W), (H, W, 1) or (H, W, 3)")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image), _PNG_PARAMS)
    if not ok:
        raise LogWriteError(f"PNG encoding failed for an image of shape {image.shape}")
    return buf.tobytes()


def decode_png(data: bytes | memoryview, channels: int) -> np.ndarray:
    """Decode PNG/JPEG bytes into a uint8 (H, W, channels) array (RGB order)."""
    buf = np.frombuffer(data, dtype=np.uint8)
    flag = cv2.IMREAD_GRAYSCALE if channels == 1 else cv2.IMREAD_COLOR
    image = cv2.imdecode(buf, flag)
    if image is None:
        raise LogReadError("image bytes do not decode as PNG/JPEG; the episode is corrupt")
    if channels == 1:
        return image[:, :, None]
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)  # ~15x cheaper than [..., ::-1].copy()


def encode_image_msg(png: bytes, stamp_ns: int, fmt: str = "png") -> bytes:
    """CDR bytes of a ``sensor_msgs/msg/CompressedImage`` holding ``png``."""
    frame = IMAGE_FRAME_ID.encode() + b"\x00"
    out = bytearray(_CDR_HEADER)
    out += struct.pack("<iII", stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000, len(frame))
    out += frame
    out += _pad(len(out) - 4)
    fmt_b = fmt.encode() + b"\x00"
    out += struct.pack("<I", len(fmt_b)) + fmt_b
    out += _pad(len(out) - 4)
    out += struct.pack("<I", len(png))
    out += png
    return bytes(out)


@dataclass(frozen=True)
class ImageMsg:
    """The parts of a decoded CompressedImage we use."""

    stamp_ns: int
    format: str
    data: memoryview


def decode_image_msg(cdr: bytes | memoryview) -> ImageMsg:
    """Parse CDR bytes of a CompressedImage without copying the image payload.

    Raises:
        LogReadError: the bytes are not a little-endian CompressedImage.
    """
    view = memoryview(cdr)
    try:
        if bytes(view[:2]) != b"\x00\x01":
            raise ValueError("not little-endian CDR")
        sec, nsec, flen = struct.unpack_from("<iII", view, 4)
        pos = 16 + flen
        pos += -(pos - 4) % 4
        (fmtlen,) = struct.unpack_from("<I", view, pos)
        fmt = bytes(view[pos + 4 : pos + 4 + fmtlen - 1]).decode()
        pos += 4 + fmtlen
        pos += -(pos - 4) % 4
        (dlen,) = struct.unpack_from("<I", view, pos)
        data = view[pos + 4 : pos + 4 + dlen]
        if len(data) != dlen:
            raise ValueError("image payload cut short")
    except (struct.error, ValueError, UnicodeDecodeError) as exc:
        raise LogReadError(f"malformed CompressedImage message: {exc}") from exc
    return ImageMsg(stamp_ns=sec * 1_000_000_000 + nsec, format=fmt, data=data)


# --- our own small types -----------------------------------------------------------------------


def encode_vector_msg(step: int, data: np.ndarray) -> bytes:
    """CDR bytes of a ``vpa_msgs/msg/Action`` or ``State`` (``uint32 step, float64[] data``).

    Hand-written because it is written every step (rosbags' serializer costs ~3× more); tested
    byte-for-byte against :func:`encode_msg`. ``data`` must be float64.
    """
    # header, step, length: 12 bytes, so the float64 payload is 8-aligned relative to byte 4
    return _CDR_HEADER + struct.pack("<II", step, data.shape[0]) + data.astype("<f8").tobytes()




def encode_msg(msgtype: str, **fields: Any) -> bytes:
    """CDR bytes of one ``vpa_msgs`` message built from ``fields``."""
    store = typestore()
    try:
        cls = store.types[msgtype]
        msg = cls(**fields)
        return bytes(store.serialize_cdr(msg, msgtype))
    except (KeyError, TypeError, ValueError, OverflowError, struct.error) as exc:
        raise LogWriteError(f"cannot encode {msgtype} from {sorted(fields)}: {exc}") from exc


def decode_msg(msgtype: str, cdr: bytes | memoryview) -> Any:
    """Decode CDR bytes of ``msgtype`` (any type in the store) into its message object."""
    try:
        return typestore().deserialize_cdr(bytes(cdr), msgtype)
    except Exception as exc:  # rosbags raises assorted errors on bad bytes
        raise LogReadError(f"cannot decode a {msgtype} message: {exc}") from exc
