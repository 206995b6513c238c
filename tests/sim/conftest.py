"""Fixtures for the simulated domains: environments that are always closed."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from vpa.sim import ENV_NAMES, Env, make_env

BLOCK_NAMES = ("two-block", "block-wall")
ROPE_NAMES = ("rope-static", "rope-moving")


@pytest.fixture
def make() -> Iterator[Callable[..., Env]]:
    """``make(name, **params)``: an environment closed when the test ends."""
    made: list[Env] = []

    def factory(name: str, **params: Any) -> Env:
        env = make_env(name, **params)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()


@pytest.fixture(params=ENV_NAMES)
def env(request: pytest.FixtureRequest, make: Callable[..., Env]) -> Env:
    """Every registered domain, reset with seed 0."""
    environment = make(request.param)
    environment.reset(seed=0)
    return environment
