"""A task: a domain scene, a start state and a goal state (what one execution tries to solve).

Tasks are data (JSON), so suites are files. ``env_params`` are ``make_env`` parameters of
the domain; keys that are not (the derived entries ``Env.params()`` adds, such as a random
wall's ``wall_center_x_m``) are accepted and checked against the scene after the reset, so a
task written from an episode's facts fails loudly when the scene does not come back.
``reset_seed`` fixes what a reset samples (random walls, moving obstacles): a suite that
samples scenes must record it. ``sample_task`` draws a random start/goal pair.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vpa.errors import SimError, SpecError


@dataclass(frozen=True)
class Task:
    """One start/goal problem.

    Attributes:
        task_id: unique name within a suite (used in execution episode ids).
        domain: the domain, e.g. ``block-wall``.
        env_params: ``make_env`` parameters (plus derived scene entries, checked).
        start_state: the object's start state (the domain's ``state_names``).
        goal_state: the goal state.
        suite: the suite it belongs to ("" when none).
        reset_seed: seed of the ``reset`` that builds the scene before the start is set.
    """

    task_id: str
    domain: str
    env_params: dict[str, Any]
    start_state: tuple[float, ...]
    goal_state: tuple[float, ...]
    suite: str = ""
    reset_seed: int = 0

    def __post_init__(self) -> None:
        problems = []
        if not self.task_id or "/" in self.task_id:
            problems.append(f"task_id {self.task_id!r} must be a non-empty name without '/'")
        for name in ("start_state", "goal_state"):
            value = getattr(self, name)
            if not value or not all(isinstance(v, int | float) and math.isfinite(v)
                                    for v in value):
                problems.append(f"{name} must be a non-empty list of finite numbers, "
                                f"got {value!r}")
        if not isinstance(self.env_params, dict):
            problems.append(f"env_params must be a dict, got {type(self.env_params).__name__}")
        if problems:
            raise SpecError(f"task {self.task_id!r}: " + "; ".join(problems))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (states as lists)."""
        d = dataclasses.asdict(self)
        d["start_state"] = list(self.start_state)
        d["goal_state"] = list(self.goal_state)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Task:
        """Rebuild from :meth:`to_dict` output; unknown or missing keys raise SpecError."""
        allowed = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(allowed))
        required = ("task_id", "domain", "start_state", "goal_state")
        missing = [k for k in required if k not in data]
        if unknown or missing:
            raise SpecError(f"task: unknown key(s) {unknown}, missing {missing}; keys are "
                            f"{allowed}")
        values = dict(data)
        values.setdefault("env_params", {})
        try:
            values["start_state"] = tuple(float(v) for v in values["start_state"])
            values["goal_state"] = tuple(float(v) for v in values["goal_state"])
        except (TypeError, ValueError) as exc:
            raise SpecError(f"task {values.get('task_id')!r}: states must be lists of numbers: "
                            f"{exc}") from exc
        return cls(**values)


def make_task_env(task: Task) -> Any:
    """Build the task's environment: make_env, reset(reset_seed), check the scene, set the start.

    Returns:
        The environment (an :class:`vpa.sim.Env`) with the object at ``start_state``; the
        goal is set with ``set_goal`` so ``step`` reports the distance.

    Raises:
        SimError: unknown domain or parameter, a scene that differs from the task's derived
            entries, or an invalid start/goal state.
    """
    from vpa.sim import make_env
    from vpa.sim.registry import REGISTRY

    entry = REGISTRY.get(task.domain)
    if entry is None:
        from vpa.sim import ENV_NAMES

        raise SimError(f"task {task.task_id!r}: unknown domain {task.domain!r}; simulated "
                       f"domains are {list(ENV_NAMES)}")
    allowed = set(entry.allowed_params)
    env = make_env(task.domain, **{k: v for k, v in task.env_params.items() if k in allowed})
    try:
        env.reset(seed=int(task.reset_seed))
        params = env.params()
        differ = [k for k, v in task.env_params.items()
                  if k not in allowed and k in params and not _same(v, params[k])]
        if differ:
            got = {k: params[k] for k in differ}
            want = {k: task.env_params[k] for k in differ}
            raise SimError(f"task {task.task_id!r}: the scene after reset(seed="
                           f"{task.reset_seed}) has {got}, the task says {want}; set the "
                           "task's reset_seed to the seed the scene was sampled with")
        env.check_state(task.goal_state)
        env.set_state(task.start_state)
        env.set_goal(task.goal_state)
    except BaseException:
        env.close()
        raise
    return env


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-9)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def sample_task(domain: str, seed: int, env_params: Mapping[str, Any] | None = None, *,
                suite: str = "", min_distance: float | None = None) -> Task:
    """A random task: reset(seed), then start and goal from ``env.sample_state``.

    Args:
        domain: the domain.
        seed: seeds the scene and the draw (task id ``<domain>-seed<seed>``).
        env_params: ``make_env`` parameters.
        suite: the suite name to record.
        min_distance: redraw the goal until it is at least this far from the start (default:
            the domain's success threshold, so no task is solved at step 0).

    Raises:
        SimError: bad domain or parameters, or no goal far enough in 100 draws.
    """
    from vpa.sim import make_env

    params = dict(env_params or {})
    with make_env(domain, **params) as env:
        env.reset(seed=seed)
        rng = np.random.default_rng([seed, 7])
        start = env.sample_state(rng)
        floor = env.success_threshold_m if min_distance is None else min_distance
        for _ in range(100):
            goal = env.sample_state(rng)
            if env.distance(start, goal) >= floor:
                break
        else:
            raise SimError(f"{domain}: no goal at least {floor} from the start in 100 draws")
    return Task(task_id=f"{domain}-seed{seed}", domain=domain, env_params=params,
                start_state=tuple(float(v) for v in start),
                goal_state=tuple(float(v) for v in goal), suite=suite, reset_seed=seed)


@dataclass(frozen=True)
class TaskList:
    """Tasks read from a file: one task object, a list of them, or ``{"tasks": [...]}``."""

    tasks: tuple[Task, ...] = field(default_factory=tuple)

    @classmethod
    def from_json(cls, data: Any, where: str = "") -> TaskList:
        """Parse the JSON value of a task file.

        Raises:
            SpecError: not a task, a list of tasks or ``{"tasks": [...]}``.
        """
        items = data.get("tasks") if isinstance(data, dict) and "tasks" in data else data
        if isinstance(items, dict):
            items = [items]
        if not isinstance(items, list) or not all(isinstance(t, dict) for t in items):
            raise SpecError(f"{where}: a task file holds a task object, a list of them or "
                            '{"tasks": [...]}')
        return cls(tuple(Task.from_dict(t) for t in items))


MAX_SEED_TASKS = 10_000
"""Most tasks one ``--seed A:B`` range draws (each builds a scene)."""


def parse_seeds(text: str) -> list[int]:
    """The seeds of ``--seed S`` (one) or ``--seed A:B`` (A, A+1, ..., B-1).

    Raises:
        SpecError: not integers, a negative seed, an empty or reversed range, or more than
            :data:`MAX_SEED_TASKS` seeds.
    """
    lo_text, sep, hi_text = text.partition(":")
    try:
        lo = int(lo_text)
        hi = int(hi_text) if sep else lo + 1
    except ValueError:
        raise SpecError(f"--seed {text!r}: expected S or A:B (integers)") from None
    if lo < 0:
        raise SpecError(f"--seed {text!r}: seeds are >= 0")
    if hi <= lo:
        raise SpecError(f"--seed {text!r}: the range A:B holds seeds A..B-1, so B must be "
                        f"greater than A (e.g. {lo}:{lo + 1})")
    if hi - lo > MAX_SEED_TASKS:
        raise SpecError(f"--seed {text!r}: {hi - lo} tasks; at most {MAX_SEED_TASKS} at once")
    return list(range(lo, hi))


def require_unsolved(task: Task) -> None:
    """Refuse a task whose start is already within the goal radius (nothing to plan or do).

    Raises:
        SpecError: the start solves the task.
        SimError: bad domain, parameters or states (see :func:`make_task_env`).
    """
    env = make_task_env(task)
    try:
        distance = env.distance(task.start_state, task.goal_state)
        threshold = env.success_threshold_m
    finally:
        env.close()
    if distance < threshold:
        raise SpecError(f"task {task.task_id!r}: the start is already within the goal radius "
                        f"(distance {distance:.3g} < success threshold {threshold:g}); nothing "
                        "to plan or execute: pick a goal farther away")
