"""The object-count check (OpenCV connected components) and the autoselect score."""

from __future__ import annotations

import numpy as np
import pytest

from vpa.domains import profile
from vpa.plan import score
from vpa.sim import make_env


@pytest.mark.parametrize(("domain", "expected"),
                         [("two-block", 2), ("block-wall", 1), ("rope-static", 1)])
def test_rendered_frames_hold_the_domains_objects(domain: str, expected: int) -> None:
    with make_env(domain) as env:
        env.reset(seed=0)
        palette, want = score.expected_objects(profile(domain).palette, env.observe())
        assert want == expected
        assert score.count_objects(env.observe(), palette) == expected
        context = env.context()
        if context is not None:
            assert score.count_objects(context, palette) == 0


def test_an_extra_block_is_counted() -> None:
    with make_env("block-wall") as env:
        env.reset(seed=0)
        env.set_state([-0.6, -0.6])
        img = env.observe()
        palette = profile("block-wall").palette
        assert score.count_objects(img, palette) == 1
        img[2:10, 54:62] = (40, 180, 60)  # a second green block in a free corner
        assert score.count_objects(img, palette) == 2
        img[30, 30] = (40, 180, 60)  # one pixel is noise, not an object
        assert score.count_objects(img, palette) == 2


def test_unknown_domain_counts_on_the_start_image() -> None:
    img = np.full((64, 64, 3), 90, np.uint8)
    img[10:20, 10:20] = 250
    img[40:50, 40:50] = 250
    palette, want = score.expected_objects(None, img)
    assert palette is None and want == 2


def test_score_formula_and_object_checks() -> None:
    c = np.array([0.0, 0.5, 1.0])
    f = np.array([1.0, 0.0, 1.0])
    np.testing.assert_allclose(score.transition_scores(c, f), [4.0, 2.25, 7.0])
    frames = np.zeros((1, 3, 64, 64, 1), np.uint8)
    frames[0, :, 10:14, 10:40] = 255  # one rope piece in every frame ...
    frames[0, 1, 50:54, 10:40] = 255  # ... but two in the middle one
    f = score.object_checks(frames, profile("rope-static").palette, 1)
    np.testing.assert_array_equal(f, [[0.0, 0.0]])  # both transitions touch the bad frame


def test_select_rules() -> None:
    s = np.array([1.0, 3.0, 2.0])
    assert score.select(s, "auto") == 1
    assert score.select(s, "first") == 0
    assert score.select(s, "index:2") == 2
    with pytest.raises(ValueError, match="only 3 candidate"):
        score.select(s, "index:3")


def _rope_frame() -> np.ndarray:
    with make_env("rope-static") as env:
        env.reset(seed=3)
        return env.observe()


def test_redraw_check_passes_the_frame_itself_and_fails_a_broken_fat_or_short_rope() -> None:
    import cv2

    rec = _rope_frame()
    palette = profile("rope-static").palette
    rope = rec[..., 0] > 191
    ys, xs = np.nonzero(rope)
    order = np.argsort(xs + 64 * ys) if np.ptp(ys) > np.ptp(xs) else np.argsort(64 * xs + ys)
    broken = rec.copy()  # a gap of 4 px across the middle of the rope
    mid = order[len(order) // 2]
    broken[max(ys[mid] - 2, 0):ys[mid] + 3, max(xs[mid] - 2, 0):xs[mid] + 3] = 0
    fat = rec.copy()
    fat[cv2.dilate(rope.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)] = 255
    short = rec.copy()  # 40% of the rope's pixels gone from one end
    drop = order[: int(0.4 * len(order))]
    short[ys[drop], xs[drop]] = 0
    speck = rec.copy()  # the rope, and a 3-pixel piece broken off
    free = np.argwhere(~cv2.dilate((rec[..., 0] > 0).astype(np.uint8),  # clear of everything
                                   np.ones((9, 9), np.uint8)).astype(bool))
    free = free[free[:, 1] < 58]
    y, x = free[len(free) // 2]
    speck[y, x:x + 3] = 255
    gen = np.stack([rec, broken, fat, short, speck])
    ok = score.redraw_checks(gen, np.stack([rec] * 5), palette)
    assert score.count_objects(broken, palette) == 2
    assert ok.tolist() == [True, False, False, False, False]
    # a slightly thinner or thicker rope is still the frame (within 30% of its pixels)
    thin = rec.copy()
    thin[ys[order[::5]], xs[order[::5]]] = 0
    assert score.redraw_checks(thin[None], rec[None], palette).tolist() == [True]
    with pytest.raises(ValueError, match="differ"):
        score.redraw_checks(gen[:2], gen[:1], palette)


def test_redraw_check_without_a_palette_compares_the_foreground() -> None:
    rec = np.full((64, 64, 3), 90, np.uint8)
    rec[10:20, 10:20] = 250
    same, moved, gone, big = rec.copy(), np.full_like(rec, 90), rec.copy(), rec.copy()
    moved[30:40, 30:40] = 250  # the object elsewhere: the redraw check does not look at where
    gone[10:20, 10:20] = 90
    big[8:24, 8:24] = 250
    ok = score.redraw_checks(np.stack([same, moved, gone, big]), np.stack([rec] * 4), None)
    assert ok.tolist() == [True, True, False, False]


def test_on_obstacles_finds_the_frames_whose_rope_lies_on_this_scenes_obstacles() -> None:
    with make_env("rope-moving") as env:
        env.reset(seed=1)
        frame, context = env.observe(), env.context()
    palette = profile("rope-moving").palette
    import cv2

    inner = cv2.erode((context[..., 0] == 128).astype(np.uint8), np.ones((7, 7), np.uint8))
    obstacle = np.argwhere(inner.astype(bool))
    assert len(obstacle) > 0
    y, x = obstacle[len(obstacle) // 2]
    on = frame.copy()
    on[y - 1:y + 2, x - 1:x + 2] = 255  # 9 rope pixels inside an obstacle
    edge = frame.copy()  # one pixel on the obstacle's rim does not count
    rim = np.argwhere((context[..., 0] == 128) & (np.roll(context[..., 0], 1, axis=1) == 0))
    edge[rim[0][0], rim[0][1]] = 255
    flags = score.on_obstacles(np.stack([frame, on, edge]), context, palette)
    assert flags.tolist() == [False, True, False]
    picked = score.on_obstacles(np.stack([frame, on, edge]), context, palette, rows=[1, 0])
    assert picked.tolist() == [True, False]  # only the rows asked for, in their order
    assert not score.on_obstacles(on[None], np.zeros_like(context), palette).any()
    assert not score.on_obstacles(on[None], context, profile("block-wall").palette).any()
