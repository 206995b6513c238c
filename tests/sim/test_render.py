"""Rendering: numpy and pybullet agree; camera geometry; one-channel preprocessing."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from vpa.errors import SimError
from vpa.sim import ENV_NAMES, Env
from vpa.sim.render import TopDownCamera, blank, fill_box, fill_stroke, to_one_channel


@pytest.mark.parametrize("name", ENV_NAMES)
def test_numpy_and_pybullet_renderers_agree(make: Callable[..., Env], name: str) -> None:
    fast = make(name)
    slow = make(name, renderer="pybullet")
    rng_fast, rng_slow = np.random.default_rng(0), np.random.default_rng(0)
    fast.reset(seed=4)
    slow.reset(seed=4)
    for _ in range(3):
        fast.step(fast.sample_action(rng_fast))
        slow.step(slow.sample_action(rng_slow))
    np.testing.assert_array_equal(fast.get_state(), slow.get_state())
    pairs = [(fast.observe(), slow.observe()), (fast.context(), slow.context())]
    for a, b in pairs:
        if a is None or b is None:
            assert a is None and b is None and not fast.has_context
            continue
        assert a.shape == b.shape == fast.image_shape
        differ = np.any(a != b, axis=2).mean()
        assert differ < 0.01  # only edge ties differ (a few pixels of 4096)


def test_camera_maps_world_to_pixels() -> None:
    cam = TopDownCamera(half_extent_m=0.8)
    assert cam.metres_per_px == pytest.approx(0.025)
    # Column 0 samples the left edge; row 63 samples the bottom edge (tiny renderer's rule).
    np.testing.assert_allclose(cam.world_to_pixel([-0.8, -0.8]), [0.0, 63.0], atol=1e-12)
    np.testing.assert_allclose(cam.world_to_pixel([0.0, 0.0]), [32.0, 31.0], atol=1e-12)
    cols = cam.world_to_pixel(np.stack([cam.sample_x_m, np.zeros(64)], axis=1))[:, 0]
    np.testing.assert_allclose(cols, np.arange(64), atol=1e-9)
    rows = cam.world_to_pixel(np.stack([np.zeros(64), cam.sample_y_m], axis=1))[:, 1]
    np.testing.assert_allclose(rows, np.arange(64), atol=1e-9)


def test_fill_box_covers_the_sample_points_inside() -> None:
    cam = TopDownCamera(half_extent_m=0.8)
    image = blank(cam, (0, 0, 0))
    fill_box(image, cam, (0.31, -0.21), (0.1, 0.05), (255, 0, 0))
    rows, cols = np.nonzero(image[:, :, 0])
    xs, ys = cam.sample_x_m[cols], cam.sample_y_m[rows]
    assert np.all(np.abs(xs - 0.31) <= 0.1) and np.all(np.abs(ys + 0.21) <= 0.05)
    # x in [0.21, 0.41] holds columns 41..48; y in [-0.26, -0.16] rows 38..41.
    assert (cols.min(), cols.max(), rows.min(), rows.max()) == (41, 48, 38, 41)
    assert len(rows) == 8 * 4


def test_fill_stroke_paints_within_the_radius() -> None:
    cam = TopDownCamera(half_extent_m=0.5)
    image = blank(cam, (0, 0, 0))
    fill_stroke(image, cam, np.array([[-0.3, 0.0], [0.3, 0.0]]), 0.05, (255, 255, 255))
    painted = np.any(image > 0, axis=2)
    gx, gy = np.meshgrid(cam.sample_x_m, cam.sample_y_m)
    dist = np.hypot(np.maximum(np.abs(gx) - 0.3, 0.0), gy)
    np.testing.assert_array_equal(painted, dist <= 0.05)


def test_to_one_channel_classifies_to_the_nearest_colour() -> None:
    rgb = np.array([[[60, 60, 60], [50, 70, 190], [230, 200, 50], [140, 130, 120]]], np.uint8)
    palette = [((60, 60, 60), 0), ((40, 80, 200), 128), ((235, 200, 40), 255)]
    out = to_one_channel(rgb, palette)
    assert out.shape == (1, 4, 1) and out.dtype == np.uint8
    assert out[0, :, 0].tolist() == [0, 128, 255, 0]
    with pytest.raises(SimError, match=r"needs an \(H, W, 3\) image; got shape \(1, 4\)"):
        to_one_channel(rgb[:, :, 0], palette)
