"""The preprocessing pipeline (paper, Fig. "Preprocessing"): crop, background removal, one
channel, 64×64."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from support.datakit import scene

from vpa.errors import ConvertError, SpecError
from vpa.ingest.preprocess import STEPS, Preprocess


def photo() -> np.ndarray:
    """A 'camera photo': a table (background) with a dark rope-like bar on it."""
    img = np.zeros((120, 160, 3), np.uint8)
    img[:] = (40, 160, 60)                     # green table
    img[50:60, 30:130] = (200, 190, 180)       # the rope
    return img


def test_default_is_a_resize_to_64() -> None:
    out = Preprocess()(scene(0, 160, 120))
    assert out.shape == (64, 64, 3) and out.dtype == np.uint8 and out.flags.c_contiguous


def test_every_step_and_the_paper_pipeline() -> None:
    pre = Preprocess.from_dict({"steps": [
        {"op": "crop", "x": 20, "y": 10, "width": 120, "height": 100},
        {"op": "remove_background", "color": [40, 160, 60], "threshold": 10},
        {"op": "grayscale"},
        {"op": "resize", "size": 64, "interpolation": "nearest"},
    ]})
    out = pre(photo())
    assert out.shape == (64, 64, 1)
    rope_gray = cv2.cvtColor(np.array([[[200, 190, 180]]], np.uint8), cv2.COLOR_RGB2GRAY)[0, 0]
    assert set(np.unique(out)) == {0, rope_gray}  # the table is gone, the rope is left


def test_background_frame_goes_through_the_steps_before_it(tmp_path: Path) -> None:
    empty = np.zeros((120, 160, 3), np.uint8)
    empty[:] = (40, 160, 60)
    empty[:, :5] = (255, 255, 255)  # only outside the crop: the frame must be cropped too
    cv2.imwrite(str(tmp_path / "bg.png"), empty[:, :, ::-1])
    pre = Preprocess.from_dict({"steps": [
        {"op": "crop", "x": 20, "y": 10, "width": 120, "height": 100},
        {"op": "remove_background", "frame": "bg.png", "threshold": 5, "fill": 0},
        {"op": "channel", "index": 0},
    ]}, base_dir=tmp_path)
    out = pre(photo())
    assert out.shape == (64, 64, 1)
    # background → 0; the rope keeps its red channel (200) somewhere
    assert out.min() == 0 and out.max() == 200
    assert pre.files() == [tmp_path / "bg.png"]


def test_fingerprint_follows_the_background_file(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "bg.png"), np.zeros((8, 8, 3), np.uint8))
    d = {"steps": [{"op": "remove_background", "frame": "bg.png"}]}
    a = Preprocess.from_dict(d, base_dir=tmp_path).fingerprint
    cv2.imwrite(str(tmp_path / "bg.png"), np.ones((8, 8, 3), np.uint8))
    b = Preprocess.from_dict(d, base_dir=tmp_path).fingerprint
    assert a != b


def test_to_dict_round_trips_every_step() -> None:
    steps: list[dict[str, Any]] = [
        {"op": "crop", "x": 1, "y": 2, "width": 30, "height": 40},
        {"op": "remove_background", "color": [1, 2, 3], "threshold": 4, "fill": [9]},
        {"op": "grayscale"}, {"op": "channel", "index": 0},
        {"op": "resize", "width": 32, "height": 16, "interpolation": "linear"}]
    assert {s["op"] for s in steps} == set(STEPS)
    pre = Preprocess.from_dict({"steps": steps, "size": 32})
    again = Preprocess.from_dict(pre.to_dict())
    assert again == pre and again.to_dict() == pre.to_dict()
    assert pre.out_shape((60, 80, 3)) == (32, 32, 1)


def test_area_resize_is_close_to_opencv_area() -> None:
    for h, w in ((480, 640), (480, 480), (300, 500)):
        img = cv2.GaussianBlur(scene(3, w, h), (0, 0), 2)  # a camera image is not razor sharp
        ours = Preprocess()(img).astype(int)
        ref = cv2.resize(img, (64, 64), interpolation=cv2.INTER_AREA).astype(int)
        assert np.abs(ours - ref).mean() < 2.5 and np.abs(ours - ref).max() <= 25


@pytest.mark.parametrize("shape", [(60, 80), (60, 80, 1), (60, 80, 4)])
def test_mono_and_rgba_inputs(shape: tuple[int, ...]) -> None:
    out = Preprocess()(np.full(shape, 7, np.uint8))
    assert out.shape == (64, 64, 1 if len(shape) == 2 or shape[2] == 1 else 3)


@pytest.mark.parametrize(("d", "match"), [
    ({"steps": [{"op": "blur"}]}, r"op = 'blur'; allowed: crop, remove_background, grayscale, "
                                  r"channel, resize"),
    ({"steps": [{"op": "crop", "x": 0, "y": 0, "width": 4, "height": 4, "w": 1}]},
     r"unknown key\(s\) w for crop; allowed: op, x, y, width, height"),
    ({"steps": [{"op": "crop", "x": 0, "y": 0, "width": 4}]}, r"'crop' needs 'height'"),
    ({"steps": [{"op": "crop", "x": 0, "y": 0, "width": "4", "height": 4}]},
     r"width = '4' must be int"),
    ({"steps": [{"op": "crop", "x": -1, "y": 0, "width": 4, "height": 4}]}, r"must be >= 0"),
    ({"steps": [{"op": "remove_background"}]}, r"exactly one of 'frame'"),
    ({"steps": [{"op": "remove_background", "color": [1, 2]}]}, r"list of 1 or 3"),
    ({"steps": [{"op": "resize", "size": 8, "interpolation": "lanczos"}]},
     r"interpolation = 'lanczos'; allowed: area, linear, nearest, cubic"),
    ({"steps": [{"op": "remove_background", "frame": "missing.png"}]}, r"missing.png"),
    ({"step": []}, r"unknown key\(s\) step; allowed: steps, size"),
    ({"steps": "crop"}, r"steps must be a list"),
])
def test_bad_tables_name_the_place_and_the_allowed_values(d: dict, match: str) -> None:
    with pytest.raises(SpecError, match=match) as info:
        Preprocess.from_dict(d, where="rope.toml [preprocess]")
    assert str(info.value).startswith("rope.toml [preprocess]")


def test_images_that_do_not_fit_raise_convert_errors(tmp_path: Path) -> None:
    crop = Preprocess.from_dict({"steps": [{"op": "crop", "x": 0, "y": 0, "width": 100,
                                            "height": 10}]})
    with pytest.raises(ConvertError, match="does not fit a 80x60 image"):
        crop(scene(0))
    cv2.imwrite(str(tmp_path / "bg.png"), np.zeros((30, 40, 3), np.uint8))
    bg = Preprocess.from_dict({"steps": [{"op": "remove_background", "frame": "bg.png"}]},
                              base_dir=tmp_path)
    with pytest.raises(ConvertError, match=r"background frame 'bg\.png' is 40x30x3"):
        bg(scene(0))
    with pytest.raises(ConvertError, match="uint8"):
        Preprocess()(np.zeros((8, 8, 3), np.float32))
    gray_then_color = Preprocess.from_dict({"steps": [
        {"op": "grayscale"}, {"op": "remove_background", "color": [1, 2, 3]}]})
    with pytest.raises(ConvertError, match="color has 3 values but the image has 1"):
        gray_then_color(scene(0))


@pytest.mark.parametrize(("steps", "size", "factor"), [
    ([{"op": "crop", "x": 80, "y": 0, "width": 480, "height": 480}], 64, 4),
    ([], 64, 4),  # 640x480: halved twice on both sides by the final resize
    ([{"op": "crop", "x": 80, "y": 0, "width": 480, "height": 480}], 32, 8),
    ([{"op": "crop", "x": 82, "y": 0, "width": 480, "height": 480}], 64, 2),  # x on 2, not 4
    ([{"op": "crop", "x": 81, "y": 0, "width": 480, "height": 480}], 64, 1),
    ([{"op": "crop", "x": 0, "y": 0, "width": 200, "height": 200}], 64, 2),  # halved once
    ([{"op": "grayscale"}, {"op": "channel", "index": 0}], 64, 4),
    ([{"op": "remove_background", "color": [0, 0, 0]}], 64, 1),  # thresholds on full pixels
    ([{"op": "resize", "size": 128}], 64, 1),
    ([{"op": "crop", "x": 0, "y": 0, "width": 700, "height": 480}], 64, 1),  # does not fit
])
def test_reduced_scale_is_chosen_only_where_the_frame_stays_the_same(
        steps: list[dict[str, Any]], size: int, factor: int) -> None:
    pre = Preprocess.from_dict({"steps": steps, "size": size})
    f, small = pre.reduced(640, 480)
    assert f == factor
    img = scene(0, 640, 480)
    if f == 1:
        assert small is pre
        return
    # the frame from the box-averaged 1/f image equals the full-size pipeline's
    quarter = img
    while quarter.shape[1] > 640 // f:
        quarter = cv2.resize(quarter, (quarter.shape[1] // 2, quarter.shape[0] // 2),
                             interpolation=cv2.INTER_AREA)
    want, got = pre(img).astype(int), small(quarter).astype(int)
    assert got.shape == want.shape
    assert np.abs(got - want).max() <= 1
