"""rope-static / rope-moving: links, obstacles, drags, images and context."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from vpa.errors import SimError
from vpa.sim import Env
from vpa.sim.rope import (
    MIN_LINKS,
    OBSTACLE_LEVEL,
    ROPE_LEVEL,
    STATIC_OBSTACLES_XY,
    RopeEnv,
    segment_box_distance,
)

ROPE_NAMES = ("rope-static", "rope-moving")
RADIUS = 0.02
LINK = 0.035


def _rope(make: Callable[..., Env], name: str = "rope-static", seed: int = 0) -> RopeEnv:
    env = make(name)
    assert isinstance(env, RopeEnv)
    env.reset(seed=seed)
    return env


def _straight_state(n: int = 20, anchor: tuple[float, float] = (-0.4, 0.0)) -> np.ndarray:
    """A straight rope along +x from the anchor (between the rope-static obstacles)."""
    x = anchor[0] + LINK * (np.arange(n) + 0.5)
    return np.stack([x, np.full(n, anchor[1])], axis=1).ravel()


def _obstacle_clearance(env: RopeEnv) -> float:
    nodes = env.rope_nodes()
    return min(float(segment_box_distance(nodes, box).min()) for box in env.obstacles) - RADIUS


@pytest.mark.parametrize("name", ROPE_NAMES)
def test_rope_has_enough_links_of_constant_length(make: Callable[..., Env], name: str) -> None:
    env = _rope(make, name)
    n = len(env.state_names) // 2
    assert n >= MIN_LINKS
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step(env.sample_action(rng))
    nodes = env.rope_nodes()
    assert nodes.shape == (n + 1, 2)
    np.testing.assert_allclose(nodes[0], [-0.4, 0.0], atol=1e-6)  # the fixed end stays put
    np.testing.assert_allclose(np.linalg.norm(np.diff(nodes, axis=0), axis=1), LINK, rtol=1e-3)
    with pytest.raises(SimError, match="n_links=10 is out of range; use 15 to 200"):
        make(name, n_links=10)


@pytest.mark.parametrize("name", ROPE_NAMES)
def test_rope_does_not_pass_through_obstacles(make: Callable[..., Env], name: str) -> None:
    env = _rope(make, name, seed=1)
    rng = np.random.default_rng(1)
    moved = 0
    for i in range(40):
        before = env.get_state()
        if i % 2:
            env.human_move(rng)
        else:
            env.step(env.sample_action(rng))
        moved += int(not np.allclose(env.get_state(), before))
        assert _obstacle_clearance(env) > -0.003, i
        assert np.all(np.abs(env.rope_nodes()) <= 0.5 - RADIUS + 0.003)  # on the table
    assert moved > 30


def test_drag_through_an_obstacle_stops_at_it(make: Callable[..., Env]) -> None:
    env = _rope(make)
    env.set_state(_straight_state())
    link = 11  # centre at x = 0.0025, right between the two obstacles
    grasp = env.get_state().reshape(-1, 2)[link]
    # Drop on the far side of the upper obstacle (y in [0.12, 0.28]).
    _, _, _, _, info = env.step([grasp[0], grasp[1], grasp[0], 0.4])
    assert info["grasped_link"] == link
    held = env.get_state().reshape(-1, 2)[link]
    assert held[1] < 0.12 - RADIUS + 0.005  # below the obstacle, not through it
    assert held[1] > 0.05  # but it was dragged up to it
    assert info["drop_miss_m"] > 0.25
    assert _obstacle_clearance(env) > -0.003


def test_free_drag_reaches_the_drop_point(make: Callable[..., Env]) -> None:
    env = _rope(make)
    env.set_state(_straight_state())
    centres = env.get_state().reshape(-1, 2)
    drop = centres[19] + [-0.1, -0.05]
    _, _, _, _, info = env.step([*centres[19], *drop])
    assert info["grasped_link"] == 19
    assert info["drop_miss_m"] < 0.01
    np.testing.assert_allclose(env.get_state().reshape(-1, 2)[19], drop, atol=0.01)


def test_grasp_out_of_reach_does_nothing(make: Callable[..., Env]) -> None:
    env = _rope(make)
    env.set_state(_straight_state())
    before = env.get_state()
    _, _, _, _, info = env.step([0.3, 0.4, -0.3, -0.4])  # nowhere near the rope
    assert info["grasped_link"] == -1
    np.testing.assert_array_equal(env.get_state(), before)


def test_sample_action_grasps_the_rope(make: Callable[..., Env]) -> None:
    env = _rope(make, "rope-moving")
    rng = np.random.default_rng(2)
    grasped = [env.step(env.sample_action(rng))[4]["grasped_link"] for _ in range(10)]
    assert all(link >= 0 for link in grasped)
    assert len(set(grasped)) > 3


def test_moving_obstacles_differ_between_seeds_static_do_not(make: Callable[..., Env]) -> None:
    static = _rope(make, "rope-static")
    moving = _rope(make, "rope-moving")
    static_layouts, moving_layouts = set(), set()
    for seed in range(4):
        static.reset(seed=seed)
        moving.reset(seed=seed)
        static_layouts.add(str(static.params()["obstacles_xy_m"]))
        moving_layouts.add(str(moving.params()["obstacles_xy_m"]))
        assert _obstacle_clearance(moving) > 0  # the rope starts clear of new obstacles
    assert static_layouts == {str([list(xy) for xy in STATIC_OBSTACLES_XY])}
    assert len(moving_layouts) == 4
    moving.reset(seed=2)
    first = moving.params()["obstacles_xy_m"]
    moving.reset(seed=2)
    assert moving.params()["obstacles_xy_m"] == first
    assert moving.params()["obstacle_size_m"] < static.params()["obstacle_size_m"]


@pytest.mark.parametrize("name", ROPE_NAMES)
def test_images_are_one_channel_rope_white_obstacles_grey(
    make: Callable[..., Env], name: str
) -> None:
    env = _rope(make, name)
    obs = env.observe()
    context = env.context()
    assert obs.shape == (64, 64, 1) and context.shape == (64, 64, 1)
    assert set(np.unique(obs)) == {0, OBSTACLE_LEVEL, ROPE_LEVEL}
    assert set(np.unique(context)) == {0, OBSTACLE_LEVEL}  # no rope in the context
    # Every rope pixel of the observation is background or obstacle in the context.
    assert np.all(context[obs == ROPE_LEVEL] != ROPE_LEVEL)
    # Obstacle pixels are where the obstacles are: compare counts with their area.
    area_px = sum(4 * b.half_xy[0] * b.half_xy[1] for b in env.obstacles) / (1.0 / 64) ** 2
    assert abs(np.count_nonzero(context == OBSTACLE_LEVEL) - area_px) < 0.2 * area_px


def test_set_state_rejects_broken_chains_and_obstacle_overlap(make: Callable[..., Env]) -> None:
    env = _rope(make)
    state = _straight_state()
    broken = state.copy()
    broken[10] += 0.05  # link 5 moved along the rope: no longer a chain
    with pytest.raises(SimError, match=r"link 5 centre .* from its joint"):
        env.set_state(broken)
    # A straight rope pointing up runs through the upper obstacle at x = 0.
    up = np.zeros((20, 2))
    up[:, 1] = -0.45 + LINK * (np.arange(20) + 0.5)
    rope = make("rope-static", anchor_x_m=0.0, anchor_y_m=-0.45)
    rope.reset(seed=0)
    with pytest.raises(SimError, match="enters an obstacle"):
        rope.set_state(up.ravel())


def test_distance_is_mean_per_link(make: Callable[..., Env]) -> None:
    env = _rope(make)
    state = _straight_state()
    shifted = state.reshape(-1, 2).copy()
    shifted[:10, 1] += 0.04  # half the links 4 cm away
    assert env.distance(state, shifted.ravel()) == pytest.approx(0.02)
    assert env.is_success(state, shifted.ravel())  # 0.02 < 0.05
    shifted[:, 1] += 0.06
    assert env.distance(state, shifted.ravel()) == pytest.approx(0.08)
    assert not env.is_success(state, shifted.ravel())


def test_unknown_and_fixed_parameters_are_rejected(make: Callable[..., Env]) -> None:
    with pytest.raises(SimError, match=r"unknown parameter\(s\) \['obstacles'\]; allowed"):
        make("rope-static", obstacles="moving")
