"""ROS image messages → uint8 arrays (H, W, 3) RGB or (H, W, 1) mono.

``sensor_msgs/Image`` of the common encodings (8- and 16-bit mono, RGB/BGR with or without
alpha, the four Bayer patterns, YUV 4:2:2) and ``sensor_msgs/CompressedImage`` (PNG, JPEG, and
whatever else OpenCV decodes). 16-bit images keep their high byte. Errors name the encoding
and what is supported.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from vpa.errors import ConvertError

RAW_IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
IMAGE_TYPES = (RAW_IMAGE_TYPE, COMPRESSED_IMAGE_TYPE)

# encoding → (channels in the message, bytes per channel, OpenCV conversion to RGB or None)
_ENCODINGS: dict[str, tuple[int, int, int | None]] = {
    "mono8": (1, 1, None),
    "8UC1": (1, 1, None),
    "mono16": (1, 2, None),
    "16UC1": (1, 2, None),
    "rgb8": (3, 1, None),
    "bgr8": (3, 1, cv2.COLOR_BGR2RGB),
    "8UC3": (3, 1, cv2.COLOR_BGR2RGB),  # OpenCV's convention for untyped 3-channel images
    "rgba8": (4, 1, cv2.COLOR_RGBA2RGB),
    "bgra8": (4, 1, cv2.COLOR_BGRA2RGB),
    "8UC4": (4, 1, cv2.COLOR_BGRA2RGB),
    "rgb16": (3, 2, None),
    "bgr16": (3, 2, cv2.COLOR_BGR2RGB),
    "rgba16": (4, 2, cv2.COLOR_RGBA2RGB),
    "bgra16": (4, 2, cv2.COLOR_BGRA2RGB),
    "bayer_rggb8": (1, 1, cv2.COLOR_BayerRGGB2RGB),
    "bayer_bggr8": (1, 1, cv2.COLOR_BayerBGGR2RGB),
    "bayer_gbrg8": (1, 1, cv2.COLOR_BayerGBRG2RGB),
    "bayer_grbg8": (1, 1, cv2.COLOR_BayerGRBG2RGB),
    "yuv422": (2, 1, cv2.COLOR_YUV2RGB_UYVY),
    "uyvy": (2, 1, cv2.COLOR_YUV2RGB_UYVY),
    "yuv422_yuy2": (2, 1, cv2.COLOR_YUV2RGB_YUY2),
    "yuyv": (2, 1, cv2.COLOR_YUV2RGB_YUY2),
}
ENCODINGS = tuple(_ENCODINGS)
"""The ``sensor_msgs/Image`` encodings :func:`decode_raw` supports."""


def decode_raw(height: int, width: int, encoding: str, step: int, is_bigendian: int,
               data: Any) -> np.ndarray:
    """Pixels of a ``sensor_msgs/Image`` as uint8 (H, W, 3) RGB or (H, W, 1) mono.

    Raises:
        ConvertError: unknown encoding, or ``data`` too short for the declared size.
    """
    spec = _ENCODINGS.get(encoding)
    if spec is None:
        raise ConvertError(f"image encoding {encoding!r} is not supported; "
                           f"supported: {', '.join(ENCODINGS)}")
    channels, depth, code = spec
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    row = width * channels * depth
    if height < 1 or width < 1 or step < row or buf.size < step * (height - 1) + row:
        raise ConvertError(f"{encoding} image {width}x{height} (step {step}) has "
                           f"{buf.size} data bytes; expected {step * height}")
    if buf.size >= step * height:  # the usual case: a plain view, no copy
        rows = buf[: step * height].reshape(height, step)[:, :row]
    else:  # the last row's padding is missing
        rows = np.lib.stride_tricks.as_strided(buf, shape=(height, row), strides=(step, 1))
    if depth == 2:
        pix = rows.view(">u2" if is_bigendian else "<u2")  # (H, W*C)
        img = (pix >> 8).astype(np.uint8)
    else:
        img = rows
    img = img.reshape(height, width, channels)
    if code is not None:
        return np.ascontiguousarray(cv2.cvtColor(np.ascontiguousarray(img), code)).reshape(
            height, width, -1)
    return np.ascontiguousarray(img)


def decode_compressed(fmt: str, data: Any) -> np.ndarray:
    """Pixels of a ``sensor_msgs/CompressedImage`` (PNG, JPEG, ...) as uint8 RGB or mono.

    Raises:
        ConvertError: the bytes do not decode.
    """
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    if img is None:
        raise ConvertError(f"compressed image (format {fmt!r}, {buf.size} bytes) does not "
                           "decode; formats OpenCV reads (png, jpeg, ...) are supported")
    return from_cv2(img)


def from_cv2(img: np.ndarray) -> np.ndarray:
    """An image as OpenCV returns it (BGR/BGRA/mono, 8 or 16 bit) → uint8 RGB or mono."""
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ConvertError(f"image of dtype {img.dtype} is not supported (8 or 16 bit only)")
    if img.ndim == 2:
        return img[:, :, None]
    if img.shape[2] == 1:
        return img
    if img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    raise ConvertError(f"image with {img.shape[2]} channels is not supported")


def decode_image(msgtype: str, msg: Any) -> np.ndarray:
    """A deserialised image message of ``msgtype`` → uint8 (H, W, 3) RGB or (H, W, 1) mono.

    Raises:
        ConvertError: ``msgtype`` is not an image type, or the image does not decode.
    """
    if msgtype == RAW_IMAGE_TYPE:
        return decode_raw(int(msg.height), int(msg.width), str(msg.encoding), int(msg.step),
                          int(msg.is_bigendian), msg.data)
    if msgtype == COMPRESSED_IMAGE_TYPE:
        return decode_compressed(str(msg.format), msg.data)
    raise ConvertError(f"{msgtype} is not an image type; use one of {IMAGE_TYPES}")


def read_image_file(path: str) -> np.ndarray:
    """An image file (PNG, JPEG, ...) as uint8 RGB or mono.

    Raises:
        ConvertError: the file is missing or does not decode.
    """
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ConvertError(f"{path}: cannot read the image (missing, or not PNG/JPEG/...)")
    return from_cv2(img)
