"""two-block: blocks never overlap or leave the table; action and success semantics."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from vpa.errors import SimError
from vpa.sim import Env

HALF_TABLE = 0.75
BLOCK = 0.2
LIMIT = HALF_TABLE - BLOCK / 2


def _check_valid(state: np.ndarray) -> None:
    pos = state.reshape(2, 2)
    assert np.all(np.abs(pos) <= LIMIT + 1e-9), pos
    gap = np.abs(pos[0] - pos[1])
    assert gap.max() >= BLOCK - 1e-9, pos  # squares overlap only if both gaps are < side


def test_blocks_never_overlap_or_leave_the_table(make: Callable[..., Env]) -> None:
    env = make("two-block")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    moved = 0
    for i in range(500):
        before = env.get_state()
        if i % 5 == 4:
            env.human_move(rng)
        else:
            # Half the pokes aim one block straight at the other, to force contacts.
            action = env.sample_action(rng)
            if i % 2:
                block = int(action[0])
                pos = before.reshape(2, 2)
                action[1:] = np.clip(pos[1 - block] - pos[block], -0.15, 0.15)
            env.step(action)
        state = env.get_state()
        _check_valid(state)
        moved += int(not np.array_equal(state, before))
    assert moved > 400


def test_pushing_into_the_other_block_stops_at_contact(make: Callable[..., Env]) -> None:
    env = make("two-block")
    env.reset(seed=0)
    env.set_state([0.0, 0.0, 0.3, 0.0])
    _, _, _, _, info = env.step([0.0, 0.15, 0.0])
    np.testing.assert_allclose(env.get_state(), [0.1, 0.0, 0.3, 0.0], atol=1e-12)
    _, _, _, _, info = env.step([0.0, 0.15, 0.1])  # blocked in x, slides in y
    np.testing.assert_allclose(env.get_state(), [0.1, 0.1, 0.3, 0.0], atol=1e-12)
    assert info["blocked"] is True
    _, _, _, _, info = env.step([1.0, -0.05, 0.0])  # block 1 moves towards block 0
    np.testing.assert_allclose(env.get_state()[2:], [0.3, 0.0], atol=1e-12)
    assert info["block"] == 1 and info["blocked"] is True


def test_blocks_stop_at_the_table_edge(make: Callable[..., Env]) -> None:
    env = make("two-block")
    env.reset(seed=0)
    env.set_state([0.6, -0.6, 0.0, 0.0])
    env.step([0.0, 0.15, -0.15])
    np.testing.assert_allclose(env.get_state()[:2], [LIMIT, -LIMIT])


@pytest.mark.parametrize(("selector", "block"), [(0.0, 0), (0.49, 0), (0.5, 1), (1.0, 1), (7.0, 1)])
def test_block_selector_rounds(make: Callable[..., Env], selector: float, block: int) -> None:
    env = make("two-block")
    env.reset(seed=0)
    env.set_state([-0.3, 0.0, 0.3, 0.0])
    _, _, _, _, info = env.step([selector, 0.0, 0.1])
    assert info["block"] == block
    moved = env.get_state().reshape(2, 2)[:, 1]
    assert moved[block] == pytest.approx(0.1) and moved[1 - block] == 0.0


def test_set_state_rejects_overlap_and_off_table(make: Callable[..., Env]) -> None:
    env = make("two-block")
    env.reset(seed=0)
    with pytest.raises(SimError, match=r"blocks 0 and 1 overlap"):
        env.set_state([0.0, 0.0, 0.1, 0.1])
    with pytest.raises(SimError, match=r"block 1 at \[0.7, 0.0\] leaves the table"):
        env.set_state([0.0, 0.0, 0.7, 0.0])
    env.set_state([0.0, 0.0, 0.2, 0.0])  # touching is allowed
    np.testing.assert_array_equal(env.get_state(), [0.0, 0.0, 0.2, 0.0])


def test_distance_is_l2_of_both_blocks_and_success_below_half(make: Callable[..., Env]) -> None:
    env = make("two-block")
    env.reset(seed=0)
    goal = np.array([0.0, 0.0, 0.4, 0.0])
    assert env.distance([0.3, 0.0, 0.4, 0.4], goal) == pytest.approx(0.5)
    assert env.distance([0.3, 0.0, 0.4, 0.3], goal) == pytest.approx(np.hypot(0.3, 0.3))
    assert not env.is_success([0.3, 0.0, 0.4, 0.4], goal)  # 0.5 is not below 0.5
    assert env.is_success([0.3, 0.0, 0.4, 0.3], goal)


def test_blocks_have_their_colours_where_the_state_says(make: Callable[..., Env]) -> None:
    env = make("two-block")
    env.reset(seed=0)
    env.set_state([-0.5, 0.5, 0.5, -0.5])
    image = env.observe()
    # (-0.5, 0.5) is the top-left quadrant, block 0 is blue; (0.5, -0.5) bottom-right, orange.
    assert tuple(image[10, 10]) == (40, 90, 220)
    assert tuple(image[53, 53]) == (235, 170, 30)
    assert tuple(image[32, 32]) == (200, 200, 200)


def test_unknown_parameter_is_rejected(make: Callable[..., Env]) -> None:
    with pytest.raises(SimError, match=r"unknown parameter\(s\) \['wall'\]"):
        make("two-block", wall="random")
