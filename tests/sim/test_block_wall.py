"""block-wall: the block never enters the wall and slides along it."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from vpa.errors import SimError
from vpa.sim import Env
from vpa.sim.block_wall import BLOCK_RGB, WALL_RGB, BlockWallEnv

HALF_BLOCK = 0.12


def _inside_wall(env: BlockWallEnv, xy: np.ndarray) -> bool:
    wall = env.wall
    reach = np.asarray(wall.half_xy) + HALF_BLOCK - 1e-9
    return bool(np.all(np.abs(xy - np.asarray(wall.center_xy)) < reach))


@pytest.mark.parametrize("wall", ["fixed", "random"])
def test_block_never_enters_the_wall(make: Callable[..., Env], wall: str) -> None:
    env = make("block-wall", wall=wall)
    assert isinstance(env, BlockWallEnv)
    rng = np.random.default_rng(1)
    blocked = 0
    for episode in range(5):
        env.reset(seed=episode)
        wall_xy = np.asarray(env.wall.center_xy)
        for i in range(100):
            state = env.get_state()
            if i % 2:
                # Aim at the wall's centre to make contacts frequent.
                action = np.clip(wall_xy - state, -0.05, 0.05) + rng.uniform(-0.02, 0.02, 2)
                _, _, _, _, info = env.step(action)
                blocked += int(info["blocked"])
            else:
                env.human_move(rng)
            xy = env.get_state()
            assert not _inside_wall(env, xy), (episode, i, xy)
            assert np.all(np.abs(xy) <= 0.8 - HALF_BLOCK + 1e-9)
    assert blocked > 20  # the wall was actually hit


def test_diagonal_push_into_the_wall_slides_along_it(make: Callable[..., Env]) -> None:
    env = make("block-wall")
    env.reset(seed=0)
    # Default wall: vertical at the centre, x in [-0.06, 0.06], y in [-0.3, 0.3].
    env.set_state([-0.2, 0.0])
    _, _, _, _, info = env.step([0.05, 0.05])
    np.testing.assert_allclose(env.get_state(), [-0.18, 0.05], atol=1e-12)  # stopped in x
    assert info["blocked"] is True
    _, _, _, _, info = env.step([0.05, 0.05])
    np.testing.assert_allclose(env.get_state(), [-0.18, 0.10], atol=1e-12)  # slides along
    assert info["blocked"] is True
    # Near the wall's end (0.3 + 0.12 for the centre) x is still blocked; y carries it past.
    env.set_state([-0.18, 0.40])
    env.step([0.05, 0.05])
    np.testing.assert_allclose(env.get_state(), [-0.18, 0.45], atol=1e-12)
    _, _, _, _, info = env.step([0.05, 0.0])  # above the wall now: free
    np.testing.assert_allclose(env.get_state(), [-0.13, 0.45], atol=1e-12)
    assert info["blocked"] is False
    env.step([0.0, -0.05])  # down onto the wall's top face
    np.testing.assert_allclose(env.get_state(), [-0.13, 0.42], atol=1e-12)
    _, _, _, _, info = env.step([0.05, -0.05])  # diagonal into the top: slides along it
    np.testing.assert_allclose(env.get_state(), [-0.08, 0.42], atol=1e-12)
    assert info["blocked"] is True


def test_fixed_wall_defaults_to_the_centre_vertical(make: Callable[..., Env]) -> None:
    env = make("block-wall")
    env.reset(seed=3)
    params = env.params()
    assert (params["wall_center_x_m"], params["wall_center_y_m"]) == (0.0, 0.0)
    assert (params["wall_half_x_m"], params["wall_half_y_m"]) == (0.06, 0.3)
    env.reset(seed=4)
    assert env.params()["wall_center_x_m"] == 0.0
    moved = make("block-wall", wall_x_m=0.3, wall_orientation="horizontal")
    moved.reset(seed=0)
    assert moved.params()["wall_half_x_m"] == 0.3 and moved.params()["wall_center_x_m"] == 0.3


def test_random_wall_moves_between_seeds(make: Callable[..., Env]) -> None:
    env = make("block-wall", wall="random")
    placements = set()
    for seed in range(6):
        env.reset(seed=seed)
        p = env.params()
        placements.add((p["wall_center_x_m"], p["wall_center_y_m"], p["wall_pose"]))
        # The wall leaves room for the block between each end and the table edge.
        centre = np.array([p["wall_center_x_m"], p["wall_center_y_m"]])
        ends = np.abs(centre) + np.array([p["wall_half_x_m"], p["wall_half_y_m"]])
        assert np.all(0.8 - ends >= 1.5 * 0.24 - 1e-9)
    assert len(placements) == 6
    env.reset(seed=2)
    again = env.params()
    env.reset(seed=2)
    assert env.params() == again


def test_context_is_the_wall_alone(make: Callable[..., Env]) -> None:
    env = make("block-wall")
    env.reset(seed=0)
    context = env.context()
    assert context is not None
    colours = {tuple(c) for c in context.reshape(-1, 3)}
    assert colours == {(200, 200, 200), WALL_RGB}  # table and wall, no block
    assert BLOCK_RGB in {tuple(c) for c in env.observe().reshape(-1, 3)}


def test_set_state_rejects_a_block_in_the_wall(make: Callable[..., Env]) -> None:
    env = make("block-wall")
    env.reset(seed=0)
    with pytest.raises(SimError, match="overlaps wall 0"):
        env.set_state([0.1, 0.0])
    env.set_state([0.18, 0.0])  # touching the wall's right face
    np.testing.assert_array_equal(env.get_state(), [0.18, 0.0])


def test_success_within_half(make: Callable[..., Env]) -> None:
    env = make("block-wall")
    env.reset(seed=0)
    assert env.is_success([0.3, 0.0], [0.3, 0.49])
    assert not env.is_success([0.3, 0.0], [0.3, 0.5])
    assert env.distance([0.0, 0.0], [0.3, 0.4]) == pytest.approx(0.5)


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"wall": "diagonal"}, r"wall='diagonal' is not allowed; choose one of \('fixed', "),
        ({"wall_x_m": 0.9}, "leaves the 1.6 m table"),
        ({"max_offset_m": -0.1}, r"must be finite numbers in \(0, 100\]; got max_offset_m=-0.1"),
        ({"table_size_m": 1e308}, r"must be finite numbers in \(0, 100\]; got table_size_m="),
        ({"wall_x_m": "left"}, r"\[-100, 100\]; got wall_x_m='left'"),
        ({"wall_y_m": float("nan")}, r"\[-100, 100\]; got wall_y_m=nan"),
    ],
)
def test_invalid_parameters_raise(make: Callable[..., Env], params: dict, match: str) -> None:
    with pytest.raises(SimError, match=match):
        make("block-wall", **params)
