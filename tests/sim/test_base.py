"""The Env contract, checked on every registered domain."""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np
import pytest

from vpa.errors import SimError
from vpa.sim import ENV_NAMES, Env


def _rollout(env: Env, seed: int, n: int) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Reset with ``seed`` and take ``n`` random pokes and human moves from a fixed policy seed."""
    env.reset(seed=seed)
    rng = np.random.default_rng(seed + 100)
    images = []
    rewards = []
    for i in range(n):
        if i % 3 == 2:
            env.human_move(rng)
            images.append(env.observe())
        else:
            obs, reward, *_ = env.step(env.sample_action(rng))
            images.append(obs)
            rewards.append(reward)
    return env.get_state(), np.stack(images), rewards


def test_spec_is_consistent(env: Env) -> None:
    spec = env.spec
    assert spec.name == env.name
    assert spec.name in ENV_NAMES
    assert len(spec.action_low) == len(spec.action_high) == len(spec.action_names)
    assert env.action_low.dtype == np.float64
    assert env.action_high.dtype == np.float64
    assert np.all(env.action_low < env.action_high)
    assert len(spec.state_names) == len(set(spec.state_names))
    assert spec.image_shape[:2] == (64, 64)
    assert spec.image_shape[2] == (1 if env.name.startswith("rope") else 3)
    assert spec.has_context == (env.name != "two-block")
    assert json.loads(json.dumps(spec.to_dict()))["name"] == env.name


def test_reset_and_step_shapes_and_dtypes(env: Env) -> None:
    obs, info = env.reset(seed=1)
    assert obs.shape == env.image_shape
    assert obs.dtype == np.uint8
    assert info["state"].shape == (len(env.state_names),)
    state = env.get_state()
    assert state.dtype == np.float64
    assert state.shape == (len(env.state_names),)
    action = env.sample_action(np.random.default_rng(0))
    assert action.shape == (len(env.action_names),)
    assert np.all(action >= env.action_low) and np.all(action <= env.action_high)
    obs, reward, terminated, truncated, info = env.step(action)
    assert obs.shape == env.image_shape and obs.dtype == np.uint8
    assert reward == 0.0  # no goal set
    assert terminated is False and truncated is False
    np.testing.assert_array_equal(info["state"], env.get_state())


def test_params_are_json_serialisable(env: Env) -> None:
    params = env.params()
    assert json.loads(json.dumps(params)) == params
    assert params  # every domain has parameters


@pytest.mark.parametrize("name", ENV_NAMES)
def test_same_seed_same_actions_bit_identical(name: str, make: Callable[..., Env]) -> None:
    first = _rollout(make(name), seed=7, n=9)
    second = _rollout(make(name), seed=7, n=9)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
    # The same environment, reset again, repeats itself too.
    env = make(name)
    _rollout(env, seed=3, n=4)
    third = _rollout(env, seed=7, n=9)
    np.testing.assert_array_equal(first[0], third[0])
    np.testing.assert_array_equal(first[1], third[1])
    # ... and another seed gives another episode.
    other = _rollout(make(name), seed=8, n=9)
    assert not np.array_equal(first[0], other[0])


def test_set_state_round_trip_reproduces_the_image(env: Env) -> None:
    rng = np.random.default_rng(3)
    for _ in range(3):
        env.step(env.sample_action(rng))
    state = env.get_state()
    image = env.observe()
    env.set_state(env.sample_state(rng))
    assert not np.array_equal(env.observe(), image)
    env.set_state(state)
    np.testing.assert_allclose(env.get_state(), state, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(env.observe(), image)


def test_sample_state_is_valid_and_settable(env: Env) -> None:
    rng = np.random.default_rng(11)
    states = [env.sample_state(rng) for _ in range(5)]
    for state in states:
        env.set_state(state)
        np.testing.assert_allclose(env.get_state(), state, atol=1e-9)
    assert not np.allclose(states[0], states[1])


def test_out_of_bound_actions_are_clipped(env: Env) -> None:
    start = env.get_state()
    action = env.sample_action(np.random.default_rng(6))
    wild = action.copy()
    wild[-1] = env.action_high[-1] + 10.0 * (env.action_high[-1] - env.action_low[-1])
    expected = action.copy()
    expected[-1] = env.action_high[-1]
    env.set_state(start)
    _, _, _, _, info = env.step(wild)
    np.testing.assert_array_equal(info["action"], expected)
    from_wild = env.get_state()
    env.set_state(start)
    env.step(expected)
    np.testing.assert_array_equal(env.get_state(), from_wild)
    assert not np.array_equal(from_wild, start)  # the action did something


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(env: Env, bad: float) -> None:
    action = env.sample_action(np.random.default_rng(0))
    action[-1] = bad
    with pytest.raises(SimError, match=r"not finite; expected shape \(\d+,\)"):
        env.step(action)


def test_wrong_action_shape_raises(env: Env) -> None:
    with pytest.raises(SimError, match=r"action has shape \(7,\); expected shape"):
        env.step(np.zeros(7))
    with pytest.raises(SimError, match="not numeric"):
        env.step(["left"] * len(env.action_names))


def test_bad_state_raises(env: Env) -> None:
    with pytest.raises(SimError, match="state has shape"):
        env.set_state(np.zeros(len(env.state_names) + 1))
    with pytest.raises(SimError, match="not finite"):
        env.set_state(np.full(len(env.state_names), np.nan))


def test_use_before_reset_and_after_close_raise(make: Callable[..., Env]) -> None:
    for name in ENV_NAMES:
        env = make(name)
        with pytest.raises(SimError, match=r"call reset\(\) before"):
            env.step(np.zeros(len(env.action_names)))
        env.reset(seed=0)
        env.close()
        env.close()  # twice is fine
        with pytest.raises(SimError, match="closed"):
            env.reset(seed=0)


def test_bad_seed_raises(env: Env) -> None:
    with pytest.raises(SimError, match="seed must be an int"):
        env.reset(seed=1.5)  # type: ignore[arg-type]


def test_context_has_no_movable_object(env: Env) -> None:
    context = env.context()
    if not env.has_context:
        assert context is None
        return
    assert context is not None
    assert context.shape == env.image_shape and context.dtype == np.uint8
    rng = np.random.default_rng(5)
    for _ in range(3):
        env.step(env.sample_action(rng))
        # The context does not change while the object moves...
        np.testing.assert_array_equal(env.context(), context)
    # ... and the observation is the context plus the object: they differ, but only where
    # the object is (it covers less than a quarter of the image).
    differs = np.any(env.observe() != context, axis=2)
    assert 0 < differs.mean() < 0.25


def test_distance_and_success_semantics(env: Env) -> None:
    state = env.get_state()
    assert env.distance(state, state) == 0.0
    assert env.is_success(state, state)
    far = env.sample_state(np.random.default_rng(2))
    d = env.distance(state, far)
    assert d > 0 and d == pytest.approx(env.distance(far, state))
    assert env.is_success(state, far) == (d < env.success_threshold_m)


def test_goal_drives_reward_and_termination(env: Env) -> None:
    rng = np.random.default_rng(4)
    env.set_goal(env.get_state())
    action = env.sample_action(rng)
    _, reward, terminated, _, info = env.step(action)
    assert reward == pytest.approx(-info["distance"])
    goal = env.goal
    assert goal is not None
    assert reward == pytest.approx(-env.distance(env.get_state(), goal))
    assert terminated == info["is_success"] == (info["distance"] < env.success_threshold_m)
    far = env.sample_state(rng)
    while env.is_success(env.get_state(), far):
        far = env.sample_state(rng)
    env.set_goal(far)
    _, reward, terminated, _, _ = env.step(env.sample_action(rng))
    assert terminated is False and reward < 0
    env.reset(seed=1)
    assert env.goal is None  # reset clears the goal
    _, reward, _, _, info = env.step(env.sample_action(rng))
    assert reward == 0.0 and "distance" not in info


def test_several_envs_coexist(make: Callable[..., Env]) -> None:
    a = make("two-block")
    b = make("two-block")
    a.reset(seed=1)
    b.reset(seed=2)
    before = a.get_state()
    b.step(b.sample_action(np.random.default_rng(0)))
    np.testing.assert_array_equal(a.get_state(), before)
    assert not np.array_equal(a.observe(), b.observe())
