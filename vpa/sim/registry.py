"""``make_env``: build a simulated domain by name, from a registry keyed by name.

Each entry pairs a domain's config dataclass with its class, plus the config fields the name
fixes (``rope-static`` and ``rope-moving`` share one class and differ in ``obstacles``).
The parameters ``make_env`` accepts are the config's fields minus the fixed ones; anything
else is an error that names the allowed parameters.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from vpa.errors import SimError
from vpa.sim.base import Env
from vpa.sim.block_wall import BlockWallConfig, BlockWallEnv
from vpa.sim.rope import RopeConfig, RopeEnv
from vpa.sim.two_block import TwoBlockConfig, TwoBlockEnv


@dataclass(frozen=True)
class EnvEntry:
    """One registered domain.

    Attributes:
        config_cls: The frozen dataclass of the domain's parameters.
        factory: Builds the environment from a config instance.
        fixed: Config fields set by the registered name (not overridable).
    """

    config_cls: type[Any]
    factory: Callable[[Any], Env]
    fixed: dict[str, Any] = field(default_factory=dict)

    @property
    def allowed_params(self) -> tuple[str, ...]:
        """The parameter names ``make_env`` accepts for this entry."""
        names = (f.name for f in dataclasses.fields(self.config_cls))
        return tuple(n for n in names if n not in self.fixed)

    def defaults(self) -> dict[str, Any]:
        """The default value of every allowed parameter."""
        config = self.config_cls(**self.fixed)
        return {name: getattr(config, name) for name in self.allowed_params}


REGISTRY: dict[str, EnvEntry] = {
    "two-block": EnvEntry(TwoBlockConfig, TwoBlockEnv),
    "block-wall": EnvEntry(BlockWallConfig, BlockWallEnv),
    "rope-static": EnvEntry(RopeConfig, RopeEnv, {"obstacles": "static"}),
    "rope-moving": EnvEntry(RopeConfig, RopeEnv, {"obstacles": "moving"}),
}

ENV_NAMES: tuple[str, ...] = tuple(REGISTRY)
"""Every registered domain name."""


def make_env(name: str, **params: Any) -> Env:
    """Build a domain by name.

    Args:
        name: One of :data:`ENV_NAMES`.
        **params: Overrides of the domain's config fields (see each ``*Config`` class).

    Returns:
        A new environment with its own pybullet client; call ``reset`` before use.

    Raises:
        SimError: If the name is unknown, a parameter is unknown (the message lists the
            allowed ones), or a parameter value is invalid.
    """
    entry = REGISTRY.get(name)
    if entry is None:
        raise SimError(f"unknown environment {name!r}; environments are {list(ENV_NAMES)!r}")
    allowed = entry.allowed_params
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise SimError(
            f"{name}: unknown parameter(s) {unknown!r}; allowed parameters are {list(allowed)!r}"
        )
    try:
        config = entry.config_cls(**entry.fixed, **params)
    except TypeError as exc:  # a value of the wrong kind deep in a check
        raise SimError(f"{name}: invalid parameters {params!r}: {exc}") from exc
    return entry.factory(config)
