"""ROS and Foxglove image messages → uint8 arrays (H, W, 3) RGB or (H, W, 1) mono.

``sensor_msgs/Image`` and ``foxglove.RawImage`` of the common encodings (8- and 16-bit mono,
RGB/BGR with or without alpha, the four Bayer patterns, YUV 4:2:2, ``16UC1``/``32FC1`` depth),
``sensor_msgs/CompressedImage`` and ``foxglove.CompressedImage`` (PNG, JPEG, and whatever else
OpenCV decodes) and ``compressedDepth`` (PNG). 16-bit intensity images keep their high byte;
depth (``16UC1`` in millimetres, ``32FC1`` in metres) becomes mono with 0 at the camera and
255 at ``depth_max_m``, and 0 where the depth is unknown (0, NaN, infinite). Errors name the
encoding and what is supported.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from vpa.errors import ConvertError
from vpa.ingest.msgtypes import COMPRESSED_IMAGE_TYPES, IMAGE_TYPES, RAW_IMAGE_TYPES, canonical

DEPTH_MAX_M = 4.0
"""The depth shown as 255 when a spec does not say ([images] depth_max_m)."""

# encoding → (channels in the message, bytes per channel, OpenCV conversion to RGB or None)
_ENCODINGS: dict[str, tuple[int, int, int | None]] = {
    "mono8": (1, 1, None),
    "8UC1": (1, 1, None),
    "mono16": (1, 2, None),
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
# depth encoding → (numpy dtype of a little-endian pixel, metres per unit)
_DEPTHS: dict[str, tuple[str, float]] = {"16UC1": ("<u2", 1e-3), "32FC1": ("<f4", 1.0)}
ENCODINGS = (*_ENCODINGS, *_DEPTHS)
"""The ``sensor_msgs/Image`` encodings :func:`decode_raw` supports."""
COMPRESSED_FORMATS = ("jpeg", "png", "16UC1; compressedDepth png",
                      "32FC1; compressedDepth png")
"""The ``CompressedImage`` formats :func:`decode_compressed` supports (and what else OpenCV
decodes)."""


def depth_to_mono(depth_m: np.ndarray, depth_max_m: float) -> np.ndarray:
    """Depth in metres (H, W) → uint8 (H, W, 1): 0 m → 0, ``depth_max_m`` and beyond → 255,
    unknown (0, NaN, infinite, negative) → 0."""
    d = np.asarray(depth_m, dtype=np.float32)
    known = np.isfinite(d) & (d > 0)
    scaled = np.where(known, d, 0.0) * np.float32(255.0 / depth_max_m) + np.float32(0.5)
    return np.clip(scaled, 0, 255).astype(np.uint8)[:, :, None]


def decode_raw(height: int, width: int, encoding: str, step: int, is_bigendian: int,
               data: Any, depth_max_m: float = DEPTH_MAX_M) -> np.ndarray:
    """Pixels of a ``sensor_msgs/Image`` as uint8 (H, W, 3) RGB or (H, W, 1) mono.

    Args:
        height / width / encoding / step / is_bigendian / data: the message's fields.
        depth_max_m: for depth encodings, the depth shown as 255.

    Raises:
        ConvertError: unknown encoding, or ``data`` too short for the declared size.
    """
    if encoding in _DEPTHS:
        dtype, unit_m = _DEPTHS[encoding]
        rows = _rows(data, height, width, 1, int(dtype[2]), step, encoding)
        pix = rows.view(dtype.replace("<", ">") if is_bigendian else dtype)  # (H, W)
        return depth_to_mono(pix.astype(np.float32) * np.float32(unit_m), depth_max_m)
    spec = _ENCODINGS.get(encoding)
    if spec is None:
        raise ConvertError(f"image encoding {encoding!r} is not supported; "
                           f"supported: {', '.join(ENCODINGS)}")
    channels, depth, code = spec
    rows = _rows(data, height, width, channels, depth, step, encoding)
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


def _rows(data: Any, height: int, width: int, channels: int, depth: int, step: int,
          encoding: str) -> np.ndarray:
    """The pixel bytes (H, W*C*depth) of a raw image, without the row padding."""
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    row = width * channels * depth
    if height < 1 or width < 1 or step < row or buf.size < step * (height - 1) + row:
        raise ConvertError(f"{encoding} image {width}x{height} (step {step}) has "
                           f"{buf.size} data bytes; expected {step * height}")
    if buf.size >= step * height:  # the usual case: a plain view, no copy
        rows = buf[: step * height].reshape(height, step)[:, :row]
    else:  # the last row's padding is missing
        rows = np.lib.stride_tricks.as_strided(buf, shape=(height, row), strides=(step, 1))
    return np.ascontiguousarray(rows)


def decode_compressed(fmt: str, data: Any, depth_max_m: float = DEPTH_MAX_M) -> np.ndarray:
    """Pixels of a ``CompressedImage`` (PNG, JPEG, ``compressedDepth`` PNG) as uint8 RGB or
    mono.

    Args:
        fmt: the message's ``format`` (``jpeg``, ``png``, ``16UC1; compressedDepth png``...).
        data: the compressed bytes.
        depth_max_m: for ``compressedDepth``, the depth shown as 255.

    Raises:
        ConvertError: an unsupported format, or bytes that do not decode.
    """
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    if "compressedDepth" in fmt:
        return _decode_compressed_depth(fmt, buf, depth_max_m)
    if _is_colour_jpeg(buf):  # straight to RGB: the same pixels, no conversion pass
        img = cv2.imdecode(buf, _IMREAD_RGB)
        if img is not None:
            return img
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    if img is None:
        raise ConvertError(f"compressed image (format {fmt!r}, {buf.size} bytes) does not "
                           f"decode; supported formats: {', '.join(COMPRESSED_FORMATS)}")
    return from_cv2(img)


# RGB straight from the decoder; EXIF orientation ignored, as IMREAD_UNCHANGED does
_IMREAD_RGB = (cv2.IMREAD_COLOR_RGB | cv2.IMREAD_IGNORE_ORIENTATION
               if hasattr(cv2, "IMREAD_COLOR_RGB") else -1)


def _is_colour_jpeg(buf: np.ndarray) -> bool:
    """A baseline or progressive JPEG of 3 components (its first SOF segment says so)."""
    if _IMREAD_RGB < 0:
        return False
    header = jpeg_header(buf)
    return header is not None and header[2] == 3


def jpeg_header(data: Any) -> tuple[int, int, int] | None:
    """(height, width, components) of a baseline or progressive JPEG, read from its first SOF
    segment; None when ``data`` is not such a JPEG."""
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    if buf.size < 4 or buf[0] != 0xFF or buf[1] != 0xD8:
        return None
    head = buf.tobytes() if buf.size < 4096 else buf[:65536].tobytes()
    pos = 2
    while pos + 4 <= len(head) and head[pos] == 0xFF:
        marker = head[pos + 1]
        length = int.from_bytes(head[pos + 2 : pos + 4], "big")
        if marker in (0xC0, 0xC1, 0xC2):  # SOF0/1/2: precision, height, width, components
            if pos + 9 >= len(head):
                return None
            return (int.from_bytes(head[pos + 5 : pos + 7], "big"),
                    int.from_bytes(head[pos + 7 : pos + 9], "big"), head[pos + 9])
        pos += 2 + length
    return None


# libjpeg's scaled IDCT: the picture at 1/2, 1/4 or 1/8 of its size, decoded from the DCT
# coefficients without the full-size picture (the "reduced" flags, without the BGR bit)
_REDUCED = {2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4,
            8: cv2.IMREAD_REDUCED_GRAYSCALE_8}


def decode_jpeg_reduced(data: Any, factor: int) -> np.ndarray | None:
    """A JPEG decoded at 1/``factor`` of its size (2, 4 or 8), uint8 (H/f, W/f, 3) RGB or
    (H/f, W/f, 1) mono, by libjpeg's scaled IDCT: each output pixel is the mean of its
    f × f block to within a grey level or two, at a fraction of a full decode.

    Returns:
        The pixels, or None when ``data`` is not a JPEG of 1 or 3 components whose sides
        ``factor`` divides (then decode it in full).
    """
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    header = jpeg_header(buf)
    if header is None or factor not in _REDUCED or _IMREAD_RGB < 0:
        return None
    height, width, components = header
    if components not in (1, 3) or height % factor or width % factor:
        return None
    colour = (cv2.IMREAD_COLOR_RGB | cv2.IMREAD_IGNORE_ORIENTATION) if components == 3 else 0
    img = cv2.imdecode(buf, _REDUCED[factor] | colour)
    want = (height // factor, width // factor)
    if img is None or img.shape[:2] != want:
        return None
    return img if img.ndim == 3 else img[:, :, None]


def _decode_compressed_depth(fmt: str, buf: np.ndarray, depth_max_m: float) -> np.ndarray:
    """image_transport's compressedDepth: a 12-byte header (int32 format, float32 quantisation
    a, b), then a 16-bit PNG of millimetres (16UC1) or of quantised inverse depth (32FC1:
    depth = a / (v - b), v = 0 unknown)."""
    parts = [p.strip() for p in fmt.split(";")]
    encoding = parts[0] if len(parts) > 1 else ""
    if "rvl" in fmt or encoding not in _DEPTHS:
        raise ConvertError(f"compressed image format {fmt!r} is not supported; supported "
                           f"formats: {', '.join(COMPRESSED_FORMATS)}")
    img = cv2.imdecode(buf[12:], cv2.IMREAD_UNCHANGED) if buf.size > 12 else None
    if img is None or img.dtype != np.uint16 or img.ndim != 2:
        raise ConvertError(f"compressedDepth image (format {fmt!r}, {buf.size} bytes) does not "
                           "decode to a 16-bit PNG after its 12-byte header")
    if encoding == "16UC1":
        return depth_to_mono(img.astype(np.float32) * np.float32(1e-3), depth_max_m)
    quant_a, quant_b = np.frombuffer(buf[4:12].tobytes(), "<f4")
    v = img.astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(v > 0, quant_a / (v - quant_b), 0.0)
    return depth_to_mono(depth, depth_max_m)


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


def decode_image(msgtype: str, msg: Any, depth_max_m: float = DEPTH_MAX_M) -> np.ndarray:
    """A deserialised image message of ``msgtype`` (any spelling) → uint8 (H, W, 3) RGB or
    (H, W, 1) mono.

    Raises:
        ConvertError: ``msgtype`` is not an image type, or the image does not decode.
    """
    name = canonical(msgtype)
    if name in RAW_IMAGE_TYPES:
        return decode_raw(int(msg.height), int(msg.width), str(msg.encoding), int(msg.step),
                          int(getattr(msg, "is_bigendian", 0)), msg.data, depth_max_m)
    if name in COMPRESSED_IMAGE_TYPES:
        return decode_compressed(str(msg.format), msg.data, depth_max_m)
    raise ConvertError(f"{msgtype} is not an image type; use one of {', '.join(IMAGE_TYPES)}")


def read_image_file(path: str) -> np.ndarray:
    """An image file (PNG, JPEG, ...) as uint8 RGB or mono.

    Raises:
        ConvertError: the file is missing or does not decode.
    """
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ConvertError(f"{path}: cannot read the image (missing, or not PNG/JPEG/...)")
    return from_cv2(img)
