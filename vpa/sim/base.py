"""The interface every simulated domain implements: :class:`Env` and its :class:`EnvSpec`.

Gymnasium-style (``reset`` / ``step`` with ``terminated`` and ``truncated``) without depending
on gymnasium. Recorders, planners and evaluators are written against this class only; the
domains are built by :func:`vpa.sim.registry.make_env`.

Conventions shared by every domain:

- Metres, a table centred at the origin, world x to the image's right, y to its top.
- Observations are uint8 ``image_shape`` arrays rendered top-down (:mod:`vpa.sim.render`).
- ``reset`` must be called before anything that reads the scene; it clears the goal.
- Each environment owns its own pybullet ``DIRECT`` client, so several coexist in a process;
  ``close`` (or leaving a ``with`` block) disconnects it.
- Same seed and same actions give bit-identical states and images.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt

from vpa.errors import SimError
from vpa.sim._bullet import p

FloatArray = npt.NDArray[np.float64]
ImageArray = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class EnvSpec:
    """The static description of a domain: what its images, actions and states look like.

    Attributes:
        name: Registered domain name, e.g. ``"two-block"``.
        image_shape: ``(H, W, C)`` of observation and context images.
        action_names: Names of the action vector's entries, units in the names.
        action_low: Lower bound of each action entry.
        action_high: Upper bound of each action entry.
        state_names: Names of the ground-truth state vector's entries.
        has_context: Whether the domain has an obstacle-only context image.
    """

    name: str
    image_shape: tuple[int, int, int]
    action_names: tuple[str, ...]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    state_names: tuple[str, ...]
    has_context: bool

    def to_dict(self) -> dict[str, Any]:
        """The spec as a JSON-serialisable dict (for episode metadata)."""
        return {
            "name": self.name,
            "image_shape": list(self.image_shape),
            "action_names": list(self.action_names),
            "action_low": list(self.action_low),
            "action_high": list(self.action_high),
            "state_names": list(self.state_names),
            "has_context": self.has_context,
        }


class Env(ABC):
    """A simulated manipulation domain with top-down image observations.

    Subclasses set the class-level attributes (or set them in ``__init__``), implement the
    abstract methods, and implement :meth:`_apply_action` for :meth:`step`.

    Attributes:
        name: Registered domain name: ``"two-block"``, ``"block-wall"``, ``"rope-static"`` or
            ``"rope-moving"``.
        image_shape: ``(64, 64, 3)`` for the blocks, ``(64, 64, 1)`` for the rope.
        action_names: Names of the action entries.
        action_low: float64 lower bounds, same length as ``action_names``.
        action_high: float64 upper bounds, same length as ``action_names``.
        state_names: Names of the ground-truth state entries.
        has_context: True when the domain has obstacles (block-wall, rope-*).
    """

    name: str
    image_shape: tuple[int, int, int]
    action_names: tuple[str, ...]
    action_low: FloatArray
    action_high: FloatArray
    state_names: tuple[str, ...]
    has_context: bool

    def __init__(self, success_threshold_m: float) -> None:
        """Initialise the bookkeeping every domain shares.

        Args:
            success_threshold_m: :meth:`is_success` holds when :meth:`distance` is below this.
        """
        self._success_threshold_m = float(success_threshold_m)
        self._goal: FloatArray | None = None
        self._rng: np.random.Generator | None = None
        self._has_reset = False
        self._closed = False

    # ----------------------------------------------------------------- public, shared

    @property
    def spec(self) -> EnvSpec:
        """The static description of this domain."""
        return EnvSpec(
            name=self.name,
            image_shape=self.image_shape,
            action_names=self.action_names,
            action_low=tuple(float(v) for v in self.action_low),
            action_high=tuple(float(v) for v in self.action_high),
            state_names=self.state_names,
            has_context=self.has_context,
        )

    @property
    def goal(self) -> FloatArray | None:
        """The goal state set by :meth:`set_goal`, or None."""
        return None if self._goal is None else self._goal.copy()

    @property
    def success_threshold_m(self) -> float:
        """:meth:`is_success` holds when :meth:`distance` is below this."""
        return self._success_threshold_m

    def reset(self, seed: int | None = None) -> tuple[ImageArray, dict[str, Any]]:
        """Start an episode: sample the scene (obstacles where they vary) and the object.

        Args:
            seed: Seeds the episode generator; None continues the current generator (a
                fresh, OS-seeded one before the first seed).

        Returns:
            The first observation and ``info`` with ``"params"`` (:meth:`params`) and
            ``"state"`` (:meth:`get_state`).

        Raises:
            SimError: If the environment is closed or ``seed`` is not an int.
        """
        self._check_open()
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
                raise SimError(f"{self.name}: seed must be an int or None; got {seed!r}")
            self._rng = np.random.default_rng(int(seed))
        elif self._rng is None:
            self._rng = np.random.default_rng()
        self._goal = None
        self._reset_scene(self._rng)
        self._has_reset = True
        return self.observe(), {"params": self.params(), "state": self.get_state()}

    def step(self, action: npt.ArrayLike) -> tuple[ImageArray, float, bool, bool, dict[str, Any]]:
        """Apply one action and observe the result.

        Entries outside ``[action_low, action_high]`` are clipped to the bounds.

        Args:
            action: ``(len(action_names),)`` finite numbers.

        Returns:
            ``(observation, reward, terminated, truncated, info)``: reward is minus
            :meth:`distance` to the goal when one is set, else 0; terminated is
            :meth:`is_success` against the goal (False without one); truncated is always
            False; info holds ``"state"``, ``"action"`` (the clipped action) and, with a
            goal, ``"distance"`` and ``"is_success"``, plus domain entries.

        Raises:
            SimError: If the action has the wrong shape or a NaN/inf entry, or
                :meth:`reset` has not been called.
        """
        self._check_ready()
        clipped = self.check_action(action)
        info = self._apply_action(clipped)
        state = self.get_state()
        info["state"] = state
        info["action"] = clipped
        reward = 0.0
        terminated = False
        if self._goal is not None:
            dist = self.distance(state, self._goal)
            reward = -dist
            terminated = dist < self._success_threshold_m
            info["distance"] = dist
            info["is_success"] = terminated
        return self.observe(), reward, terminated, False, info

    def check_action(self, action: npt.ArrayLike) -> FloatArray:
        """Validate an action and clip it to the bounds.

        Args:
            action: Candidate action.

        Returns:
            A new float64 array clipped to ``[action_low, action_high]``.

        Raises:
            SimError: If the action is not numeric, has the wrong shape, or has a NaN/inf.
        """
        expected = (len(self.action_names),)
        try:
            arr = np.array(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise SimError(
                f"{self.name}: action {action!r} is not numeric; expected shape {expected} "
                f"for {self.action_names}"
            ) from exc
        if arr.shape != expected:
            raise SimError(
                f"{self.name}: action has shape {arr.shape}; expected shape {expected} for "
                f"{self.action_names}"
            )
        if not np.all(np.isfinite(arr)):
            raise SimError(
                f"{self.name}: action {arr.tolist()!r} is not finite; expected shape "
                f"{expected} with values in [{self.action_low.tolist()}, "
                f"{self.action_high.tolist()}]"
            )
        return np.clip(arr, self.action_low, self.action_high)

    def set_goal(self, state: npt.ArrayLike | None) -> None:
        """Set (or clear, with None) the goal state used by :meth:`step`'s reward.

        Raises:
            SimError: If the goal is not a finite state vector.
        """
        self._goal = None if state is None else self.check_state(state)

    def is_success(self, state: npt.ArrayLike, goal: npt.ArrayLike) -> bool:
        """Whether ``state`` is within ``success_threshold_m`` of ``goal`` (:meth:`distance`)."""
        return self.distance(state, goal) < self._success_threshold_m

    def check_state(self, state: npt.ArrayLike) -> FloatArray:
        """Validate the shape and finiteness of a state vector.

        Returns:
            A new float64 array.

        Raises:
            SimError: If it has the wrong shape or a NaN/inf entry.
        """
        expected = (len(self.state_names),)
        try:
            arr = np.array(state, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise SimError(f"{self.name}: state {state!r} is not numeric") from exc
        if arr.shape != expected:
            raise SimError(
                f"{self.name}: state has shape {arr.shape}; expected shape {expected} for "
                f"{self.state_names[:4]}..."
            )
        if not np.all(np.isfinite(arr)):
            raise SimError(f"{self.name}: state {arr.tolist()!r} is not finite")
        return arr

    def close(self) -> None:
        """Release the pybullet client. Safe to call twice."""
        if not self._closed:
            self._closed = True
            self._close()

    def __enter__(self) -> Env:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ------------------------------------------------------------ public, per domain

    @abstractmethod
    def observe(self) -> ImageArray:
        """A uint8 ``image_shape`` image of the current scene."""

    @abstractmethod
    def context(self) -> ImageArray | None:
        """The scene without the movable object (obstacles alone), or None without obstacles."""

    @abstractmethod
    def get_state(self) -> FloatArray:
        """The ground-truth state, float64, matching ``state_names``."""

    @abstractmethod
    def set_state(self, state: npt.ArrayLike) -> None:
        """Put the movable object in ``state`` (obstacles are kept).

        Raises:
            SimError: If the state is malformed or not valid in the current scene.
        """

    @abstractmethod
    def params(self) -> dict[str, Any]:
        """JSON-serialisable parameters of the current episode (config and sampled scene)."""

    @abstractmethod
    def sample_action(self, rng: np.random.Generator) -> FloatArray:
        """The random-poke policy: a random in-bounds action that interacts with the object."""

    @abstractmethod
    def human_move(self, rng: np.random.Generator) -> None:
        """Move the object directly, as a person's hand would (no robot action)."""

    @abstractmethod
    def distance(self, state: npt.ArrayLike, goal: npt.ArrayLike) -> float:
        """The paper's distance between two states, in metres."""

    @abstractmethod
    def sample_state(self, rng: np.random.Generator) -> FloatArray:
        """A random valid state of the current scene (for start/goal task suites)."""

    # ----------------------------------------------------------------- for subclasses

    @abstractmethod
    def _reset_scene(self, rng: np.random.Generator) -> None:
        """Sample this episode's scene and object state from ``rng``."""

    @abstractmethod
    def _apply_action(self, action: FloatArray) -> dict[str, Any]:
        """Apply a validated, clipped action; return domain-specific ``info`` entries."""

    @abstractmethod
    def _close(self) -> None:
        """Disconnect the pybullet client."""

    def _check_open(self) -> None:
        if self._closed:
            raise SimError(f"{self.name}: environment is closed; make a new one with make_env")

    def _check_ready(self) -> None:
        self._check_open()
        if not self._has_reset:
            raise SimError(f"{self.name}: call reset() before using the environment")


MAX_PARAM = 100.0
"""Largest value of any size, distance, speed or duration parameter: the scenes are table
tops a camera sees at 64 px; ``table_size_m = 1e308`` is a typo, not a scene."""


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def require_positive(domain: str, **values: float) -> None:
    """Raise SimError naming every parameter that is not a finite number in (0, MAX_PARAM].

    Args:
        domain: Domain name for the message.
        **values: Parameter names and values to check.

    Raises:
        SimError: Listing every offending parameter at once.
    """
    bad = [
        f"{key}={value!r}"
        for key, value in values.items()
        if not _is_number(value) or not np.isfinite(value) or not 0 < value <= MAX_PARAM
    ]
    if bad:
        raise SimError(f"{domain}: parameters must be finite numbers in (0, {MAX_PARAM:g}]; got "
                       f"{', '.join(bad)}")


def require_number(domain: str, **values: float) -> None:
    """Raise SimError naming every parameter that is not a finite number in
    [-MAX_PARAM, MAX_PARAM] (positions, which may be negative).

    Raises:
        SimError: Listing every offending parameter at once.
    """
    bad = [
        f"{key}={value!r}"
        for key, value in values.items()
        if not _is_number(value) or not np.isfinite(value) or abs(value) > MAX_PARAM
    ]
    if bad:
        raise SimError(f"{domain}: parameters must be finite numbers in [-{MAX_PARAM:g}, "
                       f"{MAX_PARAM:g}]; got {', '.join(bad)}")


def require_choice(domain: str, key: str, value: object, allowed: tuple[str, ...]) -> None:
    """Raise SimError unless ``value`` is one of ``allowed``.

    Raises:
        SimError: Naming the parameter, the bad value and the allowed values.
    """
    if value not in allowed:
        raise SimError(f"{domain}: {key}={value!r} is not allowed; choose one of {allowed!r}")


def connect_direct(domain: str) -> int:
    """Open a new headless pybullet client (``DIRECT``) owned by one environment.

    Raises:
        SimError: If pybullet refuses the connection.
    """
    client = int(p.connect(p.DIRECT))
    if client < 0:
        raise SimError(f"{domain}: pybullet refused a DIRECT connection; close unused envs")
    return client
