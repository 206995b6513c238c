"""Policies that move the object while a recorder watches, keyed by name.

- ``random-poke``: the robot's self-supervised pokes (``env.sample_action``); each action is
  recorded, so the episode is ``labelled``.
- ``human``: a person's hand moves the object directly (``env.human_move``); nothing is
  recorded but the observations, so the episode is ``observation``.

A policy advances the environment by one step and returns the new observation and the
action applied (clipped to the bounds, as the simulator applied it), or None.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from vpa.constants import STREAM_LABELLED, STREAM_OBSERVATION
from vpa.errors import SpecError


class Policy(Protocol):
    """One step of an interaction: move the world, say what was done."""

    @property
    def name(self) -> str:
        """The registry name."""
        ...

    @property
    def stream(self) -> str:
        """The stream its episodes belong to (``labelled`` or ``observation``)."""
        ...

    def advance(self, env: Any, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
        """Move the object one step.

        Args:
            env: a ``vpa.sim`` environment, reset.
            rng: the episode's policy generator.

        Returns:
            (observation after the step, action applied or None when no action exists).
        """
        ...


@dataclass(frozen=True)
class RandomPoke:
    """The robot pokes the object at random (``env.sample_action``); actions are recorded."""

    name: str = "random-poke"
    stream: str = STREAM_LABELLED

    def advance(self, env: Any, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
        """Sample an action, apply it, return the observation and the clipped action."""
        obs, _, _, _, info = env.step(env.sample_action(rng))
        return obs, np.asarray(info["action"], dtype=np.float64)


@dataclass(frozen=True)
class Human:
    """A hand moves the object (``env.human_move``); no action exists to record."""

    name: str = "human"
    stream: str = STREAM_OBSERVATION

    def advance(self, env: Any, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray | None]:
        """Move the object directly; return the observation and None."""
        env.human_move(rng)
        return env.observe(), None


POLICIES: dict[str, Callable[[], Policy]] = {
    "random-poke": RandomPoke,
    "human": Human,
}
"""Every policy by name: a factory taking no arguments."""


def make_policy(name: str) -> Policy:
    """The policy called ``name``.

    Raises:
        SpecError: no such policy.
    """
    try:
        factory = POLICIES[name]
    except KeyError:
        raise SpecError(f"unknown policy {name!r}; allowed: "
                        f"{', '.join(repr(n) for n in POLICIES)}") from None
    return factory()


def policy_stream(name: str) -> str:
    """The stream a policy records (``labelled`` or ``observation``)."""
    return make_policy(name).stream
