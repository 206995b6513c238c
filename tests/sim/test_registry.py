"""make_env: the registry of domains and its parameter checking."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from vpa.errors import SimError
from vpa.sim import ENV_NAMES, Env
from vpa.sim.registry import REGISTRY


def test_registered_names() -> None:
    assert ENV_NAMES == ("two-block", "block-wall", "rope-static", "rope-moving")
    assert set(REGISTRY) == set(ENV_NAMES)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_make_env_builds_the_named_domain(make: Callable[..., Env], name: str) -> None:
    env = make(name)
    assert env.name == name
    assert isinstance(env, Env)
    env.reset(seed=0)
    # The episode parameters start with the config make_env accepts, at its defaults.
    params = env.params()
    for key, value in REGISTRY[name].defaults().items():
        assert params[key] == value or (key == "obstacle_size_m" and value is None)


def test_unknown_name_lists_the_names() -> None:
    with pytest.raises(
        SimError,
        match=r"unknown environment 'three-block'; environments are "
        r"\['two-block', 'block-wall', 'rope-static', 'rope-moving'\]",
    ):
        from vpa.sim import make_env

        make_env("three-block")


def test_unknown_parameter_names_it_and_the_allowed(make: Callable[..., Env]) -> None:
    with pytest.raises(
        SimError,
        match=r"two-block: unknown parameter\(s\) \['colour'\]; allowed "
        r"parameters are \['table_size_m', 'block_size_m', ",
    ):
        make("two-block", colour="red")


def test_parameters_override_the_config(make: Callable[..., Env]) -> None:
    env = make("two-block", max_offset_m=0.05)
    assert env.action_high.tolist() == [1.0, 0.05, 0.05]
    rope = make("rope-moving", n_links=16)
    assert len(rope.state_names) == 32


@pytest.mark.parametrize(
    ("name", "params", "match"),
    [
        ("two-block", {"renderer": "opengl"}, r"renderer='opengl' is not allowed"),
        ("two-block", {"block_size_m": "big"},
         r"must be finite numbers in \(0, 100\]; got block_size_m="),
        ("two-block", {"table_size_m": 1e308},
         r"must be finite numbers in \(0, 100\]; got table_size_m=1e\+308"),
        ("rope-static", {"n_links": 10**9}, r"n_links=1000000000 is out of range; use 15 to 200"),
        ("rope-moving", {"anchor_y_m": "left"},
         r"must be finite numbers in \[-100, 100\]; got anchor_y_m='left'"),
        ("rope-static", {"n_links": 20.5}, "n_links must be an int"),
        ("rope-static", {"anchor_x_m": 0.7}, "anchor .* is off the table"),
    ],
)
def test_invalid_values_raise(
    make: Callable[..., Env], name: str, params: dict, match: str
) -> None:
    with pytest.raises(SimError, match=match):
        make(name, **params)
