"""ROS image messages → RGB/mono arrays, every supported encoding."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from support.datakit import depth_to_mono, scene

from vpa.errors import ConvertError
from vpa.ingest.ros_images import (
    ENCODINGS,
    decode_compressed,
    decode_jpeg_reduced,
    decode_raw,
    jpeg_header,
)

RGB = scene(1, 8, 6)
H, W = RGB.shape[:2]


def _encode(encoding: str) -> tuple[np.ndarray, np.ndarray]:
    """(message bytes (H, step), expected RGB or mono) for ``encoding``."""
    gray = cv2.cvtColor(RGB, cv2.COLOR_RGB2GRAY)
    if encoding in ("mono8", "8UC1"):
        return gray, gray[:, :, None]
    if encoding == "mono16":
        return (gray.astype("<u2") << 8).view(np.uint8), gray[:, :, None]
    if encoding == "16UC1":  # depth in mm, 0 (unknown) in the first row
        mm = (np.arange(H * W).reshape(H, W) * 97 % 5000).astype("<u2")
        mm[0] = 0
        return mm.view(np.uint8), depth_to_mono(mm.astype(np.float32) / 1000)
    if encoding == "32FC1":  # depth in m, NaN and inf unknown
        m = (np.arange(H * W).reshape(H, W) * 0.037 % 5.0).astype("<f4")
        m[0, :3] = (np.nan, np.inf, -1.0)
        return m.view(np.uint8), depth_to_mono(m)
    if encoding == "rgb8":
        return RGB.reshape(H, -1), RGB
    if encoding in ("bgr8", "8UC3"):
        return RGB[:, :, ::-1].reshape(H, -1), RGB
    alpha = np.full((H, W, 1), 255, np.uint8)
    if encoding == "rgba8":
        return np.concatenate([RGB, alpha], 2).reshape(H, -1), RGB
    if encoding in ("bgra8", "8UC4"):
        return np.concatenate([RGB[:, :, ::-1], alpha], 2).reshape(H, -1), RGB
    if encoding in ("rgb16", "bgr16", "rgba16", "bgra16"):
        base = RGB if encoding.startswith("rgb") else RGB[:, :, ::-1]
        if "a" in encoding[3:]:
            base = np.concatenate([base, alpha], 2)
        return (base.astype("<u2") << 8).view(np.uint8).reshape(H, -1), RGB
    if encoding.startswith("bayer_"):
        pattern = encoding[6:10].upper()
        code = {"RGGB": cv2.COLOR_BayerRGGB2RGB, "BGGR": cv2.COLOR_BayerBGGR2RGB,
                "GBRG": cv2.COLOR_BayerGBRG2RGB, "GRBG": cv2.COLOR_BayerGRBG2RGB}[pattern]
        mosaic = (np.arange(H * W).reshape(H, W) % 251).astype(np.uint8)
        return mosaic, cv2.cvtColor(mosaic, code)
    if encoding in ("yuv422", "uyvy", "yuv422_yuy2", "yuyv"):
        packed = (np.arange(H * W * 2).reshape(H, W * 2) % 241).astype(np.uint8)
        code = cv2.COLOR_YUV2RGB_UYVY if encoding in ("yuv422", "uyvy") else \
            cv2.COLOR_YUV2RGB_YUY2
        return packed, cv2.cvtColor(packed.reshape(H, W, 2), code)
    raise AssertionError(encoding)


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_every_encoding(encoding: str) -> None:
    data, want = _encode(encoding)
    got = decode_raw(H, W, encoding, data.shape[1], 0, data.tobytes())
    np.testing.assert_array_equal(got, want)


def test_row_padding_and_big_endian() -> None:
    data, want = _encode("rgb8")
    padded = np.concatenate([data, np.zeros((H, 8), np.uint8)], axis=1)
    np.testing.assert_array_equal(decode_raw(H, W, "rgb8", padded.shape[1], 0,
                                             padded.tobytes()), want)
    gray = cv2.cvtColor(RGB, cv2.COLOR_RGB2GRAY)
    big = (gray.astype(">u2") << 8 | 3).astype(">u2").view(np.uint8)
    np.testing.assert_array_equal(decode_raw(H, W, "mono16", 2 * W, 1, big.tobytes()),
                                  gray[:, :, None])


def test_bad_raw_images() -> None:
    with pytest.raises(ConvertError, match=r"encoding '64FC1' is not supported; supported: "
                       "mono8, .*16UC1, 32FC1$"):
        decode_raw(H, W, "64FC1", 8 * W, 0, b"\0" * 8 * W * H)
    with pytest.raises(ConvertError, match=r"rgb8 image 8x6 \(step 24\) has 10 data bytes"):
        decode_raw(H, W, "rgb8", 3 * W, 0, b"\0" * 10)


def test_compressed_png_jpeg_and_garbage() -> None:
    _, png = cv2.imencode(".png", RGB[:, :, ::-1])
    np.testing.assert_array_equal(decode_compressed("png", png.tobytes()), RGB)
    _, gpng = cv2.imencode(".png", RGB[:, :, 0])
    assert decode_compressed("png", gpng.tobytes()).shape == (H, W, 1)
    _, jpg = cv2.imencode(".jpg", RGB[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 100])
    assert np.abs(decode_compressed("jpeg", jpg.tobytes()).astype(int) - RGB).mean() < 8
    with pytest.raises(ConvertError, match="does not decode"):
        decode_compressed("jpeg", b"not an image")


@pytest.mark.parametrize("sampling", ["411", "422", "444", "progressive"])
def test_colour_jpeg_straight_to_rgb_is_the_same_pixels(sampling: str) -> None:
    img = scene(3, 97, 61)
    params = [cv2.IMWRITE_JPEG_QUALITY, 80]
    if sampling == "progressive":
        params += [cv2.IMWRITE_JPEG_PROGRESSIVE, 1]
    else:
        params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
                   getattr(cv2, f"IMWRITE_JPEG_SAMPLING_FACTOR_{sampling}")]
    _, jpg = cv2.imencode(".jpg", img[:, :, ::-1], params)
    bgr = cv2.imdecode(jpg, cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(decode_compressed("jpeg", jpg.tobytes()), bgr[:, :, ::-1])



@pytest.mark.parametrize("channels", [3, 1])
@pytest.mark.parametrize("factor", [2, 4, 8])
def test_reduced_jpeg_decode_is_the_block_mean_of_the_full_decode(channels: int,
                                                                   factor: int) -> None:
    img = scene(3, 640, 480)
    src = img[:, :, ::-1] if channels == 3 else img[:, :, 0]
    ok, jpg = cv2.imencode(".jpg", src, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok and jpeg_header(jpg) == (480, 640, channels)
    small = decode_jpeg_reduced(jpg.tobytes(), factor)
    assert small is not None and small.shape == (480 // factor, 640 // factor, channels)
    def block_mean(a: np.ndarray) -> np.ndarray:
        return a.reshape(480 // factor, factor, 640 // factor, factor, channels).mean((1, 3))

    full = block_mean(decode_compressed("jpeg", jpg.tobytes()))
    truth = block_mean(img if channels == 3 else img[:, :, :1])
    # as close to the source's block means as the full decode is (the JPEG's own loss; at
    # 1/2 the colour is not upsampled, which moves sharp coloured edges a little)
    assert np.abs(small - truth).mean() <= np.abs(full - truth).mean() + 1.0
    assert np.abs(small - full).mean() < 2.0
    # sides the factor does not divide, other factors, and other data: decode in full
    ok, odd = cv2.imencode(".jpg", src[:478, :638])
    assert decode_jpeg_reduced(odd.tobytes(), 4) is None
    assert decode_jpeg_reduced(jpg.tobytes(), 3) is None
    assert decode_jpeg_reduced(cv2.imencode(".png", src)[1].tobytes(), 2) is None
    assert jpeg_header(b"\xff\xd8\xff") is None
