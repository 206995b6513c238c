"""Task suites: seeded files of start/goal tasks, one per experiment of the paper.

    suite = make_suite("block-wall")                 # deterministic from its seed
    suite.save("suites/block-wall.json")             # what `vpa eval --make-suite` writes
    suite = load_suite("block-wall")                 # suites/block-wall.json (or regenerated)

Suites (kinds) and their constraints:

- ``two-block``: 50 random start/goal pairs (paper, Table I: "50 random initial and goal
  configurations that were not in the data"), at least the success radius (0.5) apart.
- ``block-wall``: 20 pairs where the wall is in the way: the straight segment from the
  start to the goal position crosses the wall (Table II: "planning ... necessary").
- ``rope-static``: 20 pairs among the fixed obstacles, at least twice the success radius
  apart (mean per-link distance 0.1: the rope has to move, often around an obstacle).
- ``rope-moving``: 20 pairs, each with its own obstacle placement (``reset_seed``), seeds not
  used in recording: the obstacles are "unseen in training".

Not in the data: the task generator draws from ``SeedSequence([SUITE_SALT, seed, i])`` and
resets with ``reset_seed = seed * 10_000 + i`` (``i`` counts draws); recorders draw
``SeedSequence(spec_seed, spawn_key=(episode,))`` and reset with 63-bit seeds derived from it,
so no recorded episode shares a generator or (but for a 1e-14 chance) a reset seed with a
suite. :func:`check_unseen` verifies this against a dataset: no task's reset seed is an
episode's seed, and no rope-moving obstacle placement is one the dataset recorded.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from vpa import __version__
from vpa.act.task import Task, make_task_env
from vpa.domains import PROFILES, SuiteKind, profile
from vpa.errors import SimError, SpecError

SUITE_FORMAT = "vpa-suite-1"
SUITE_SALT = 0x5017E  # first word of every suite generator's seed sequence
SUITES_DIR = Path(__file__).resolve().parents[2] / "suites"
"""Where the committed suite files live (the repository's ``suites/``)."""
_MAX_DRAWS = 200  # draws per task before giving up on the constraints


SUITE_KINDS: Mapping[str, SuiteKind] = MappingProxyType(
    {name: p.suite for name, p in PROFILES.items()})
"""How each domain's suite is generated (its profile's :attr:`~DomainProfile.suite`); a
suite kind is named after its domain."""


@dataclass(frozen=True)
class Suite:
    """A named list of tasks and how it was made.

    Attributes:
        name: the suite's name (also each task's ``suite``).
        kind: the generator (a key of :data:`SUITE_KINDS`).
        domain: the domain of every task.
        seed: the generator's seed.
        tasks: the tasks, in order.
        constraints: what every task satisfies (for the file's reader).
        description: one line.
    """

    name: str
    kind: str
    domain: str
    seed: int
    tasks: tuple[Task, ...]
    constraints: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    def to_dict(self) -> dict[str, Any]:
        """The file's JSON value (readable by :class:`vpa.act.task.TaskList` too)."""
        return {"format": SUITE_FORMAT, "name": self.name, "kind": self.kind,
                "domain": self.domain, "seed": self.seed, "description": self.description,
                "constraints": self.constraints, "vpa_version": __version__,
                "tasks": [t.to_dict() for t in self.tasks]}

    def to_json(self) -> str:
        """The file's text (stable: sorted keys, one task field per line)."""
        return json.dumps(self.to_dict(), indent=1, sort_keys=True) + "\n"

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "") -> Suite:
        """Parse a suite file's JSON value.

        Raises:
            SpecError: not a suite file, or a bad task.
        """
        if not isinstance(data, dict) or data.get("format") != SUITE_FORMAT:
            raise SpecError(f"{where}: not a suite file (format {SUITE_FORMAT!r}); make one "
                            "with `vpa eval --make-suite KIND`")
        missing = [k for k in ("name", "kind", "domain", "seed", "tasks") if k not in data]
        if missing:
            raise SpecError(f"{where}: suite file lacks {missing}")
        tasks = tuple(Task.from_dict(t) for t in data["tasks"])
        bad = sorted({t.domain for t in tasks} - {data["domain"]})
        if bad:
            raise SpecError(f"{where}: tasks of domains {bad} in a {data['domain']} suite")
        ids = [t.task_id for t in tasks]
        if len(set(ids)) != len(ids):
            raise SpecError(f"{where}: task ids repeat; every task needs its own id")
        return cls(name=str(data["name"]), kind=str(data["kind"]), domain=str(data["domain"]),
                   seed=int(data["seed"]), tasks=tasks,
                   constraints=dict(data.get("constraints") or {}),
                   description=str(data.get("description", "")))

    def save(self, path: str | Path) -> Path:
        """Write the suite file (atomically)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.name}.tmp")
        tmp.write_text(self.to_json())
        os.replace(tmp, p)
        return p

    def head(self, n: int) -> Suite:
        """The suite cut to its first ``n`` tasks (0: all)."""
        if n <= 0 or n >= len(self.tasks):
            return self
        return Suite(self.name, self.kind, self.domain, self.seed, self.tasks[:n],
                     self.constraints, self.description)


def load_suite(name_or_path: str | Path) -> Suite:
    """A suite from a file, or by kind name (``suites/<kind>.json``, else regenerated).

    Raises:
        SpecError: no such file or kind, or not a suite file.
    """
    p = Path(name_or_path)
    if p.is_file():
        try:
            data = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise SpecError(f"{p}: not readable as JSON ({exc})") from exc
        return Suite.from_dict(data, str(p))
    name = str(name_or_path)
    if name in SUITE_KINDS:
        committed = SUITES_DIR / f"{name}.json"
        if committed.is_file():
            return load_suite(committed)
        return make_suite(name)
    raise SpecError(f"{name_or_path}: no such suite file or suite kind; kinds are "
                    f"{sorted(SUITE_KINDS)} (files in {SUITES_DIR})")


# --- generation -----------------------------------------------------------------------------
def segment_crosses_box(a: np.ndarray, b: np.ndarray, center: np.ndarray,
                        half: np.ndarray) -> bool:
    """Whether the segment from ``a`` to ``b`` meets the axis-aligned box (slab test)."""
    lo, hi = center - half, center + half
    d = b - a
    t0, t1 = 0.0, 1.0
    for axis in (0, 1):
        if abs(d[axis]) < 1e-15:
            if not lo[axis] <= a[axis] <= hi[axis]:
                return False
            continue
        ta, tb = (lo[axis] - a[axis]) / d[axis], (hi[axis] - a[axis]) / d[axis]
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
        if t0 > t1:
            return False
    return True


def wall_box(env: Any) -> tuple[np.ndarray, np.ndarray]:
    """Block-wall: (centre, half extents) of the current scene's wall, metres, (x, y) each."""
    params = env.params()
    return (np.array([params["wall_center_x_m"], params["wall_center_y_m"]]),
            np.array([params["wall_half_x_m"], params["wall_half_y_m"]]))


def wall_in_the_way(task: Task) -> bool:
    """Block-wall: the straight segment from the start to the goal crosses the wall."""
    with make_task_env(task) as env:
        center, half = wall_box(env)
    return segment_crosses_box(np.asarray(task.start_state[:2]), np.asarray(task.goal_state[:2]),
                               center, half)


Check = Callable[[Any, np.ndarray, np.ndarray], bool]


def _wall_check(env: Any, start: np.ndarray, goal: np.ndarray) -> bool:
    return segment_crosses_box(start[:2], goal[:2], *wall_box(env))


def make_suite(kind: str, *, seed: int | None = None, tasks: int | None = None,
               name: str | None = None) -> Suite:
    """Generate a suite: deterministic from (kind, seed, tasks).

    Args:
        kind: a key of :data:`SUITE_KINDS`.
        seed: the generator's seed (default: the kind's, that of the committed file).
        tasks: how many tasks (default: the kind's).
        name: the suite's name (default: the kind).

    Raises:
        SpecError: unknown kind or a bad count.
        SimError: the constraints could not be met.
    """
    from vpa.sim import make_env

    if kind not in SUITE_KINDS:
        raise SpecError(f"unknown suite kind {kind!r}; kinds are {sorted(SUITE_KINDS)}")
    k = SUITE_KINDS[kind]
    seed = k.seed if seed is None else int(seed)
    n = k.tasks if tasks is None else int(tasks)
    if n < 1:
        raise SpecError(f"a suite needs at least one task, got {n}")
    suite_name = name or kind
    check: Check | None = _wall_check if k.wall_in_the_way else None
    out: list[Task] = []
    domain = profile(kind).name
    with make_env(profile(kind).env, **k.env_params) as env:
        floor = k.min_distance_factor * env.success_threshold_m
        draw = 0
        while len(out) < n:
            if draw >= _MAX_DRAWS * n:
                raise SimError(f"{kind}: only {len(out)} of {n} tasks met the constraints in "
                               f"{draw} draws; loosen them or change the seed")
            reset_seed = seed * 10_000 + draw
            rng = np.random.default_rng([SUITE_SALT, seed, draw])
            draw += 1
            env.reset(seed=reset_seed)
            start = env.sample_state(rng)
            goal = env.sample_state(rng)
            if env.distance(start, goal) < floor:
                continue
            if check is not None and not check(env, start, goal):
                continue
            out.append(Task(
                task_id=f"{suite_name}-{len(out):03d}", domain=domain,
                env_params=_scene_params(k, k.env_params, env.params()),
                start_state=tuple(float(v) for v in start),
                goal_state=tuple(float(v) for v in goal), suite=suite_name,
                reset_seed=reset_seed))
        constraints: dict[str, Any] = {"min_distance": floor,
                                       "success_threshold_m": env.success_threshold_m}
    if k.wall_in_the_way:
        constraints["wall_in_the_way"] = True
    if k.scene_per_task:
        constraints["obstacles_unseen"] = True
    return Suite(suite_name, kind, domain, seed, tuple(out), constraints, k.description)


def _scene_params(kind: SuiteKind, params: Mapping[str, Any], scene: dict[str, Any]
                  ) -> dict[str, Any]:
    """The task's env params: the make_env ones, plus the sampled scene where it varies
    (checked by :func:`vpa.act.task.make_task_env` after the reset)."""
    out = dict(params)
    if kind.scene_per_task:
        out["obstacles_xy_m"] = [[round(float(v), 12) for v in xy] for xy in
                                 scene["obstacles_xy_m"]]
    return out


def check_suite(suite: Suite) -> list[str]:
    """Every task that breaks its suite's constraints (empty: all hold).

    Each task's scene is rebuilt from its file alone (:func:`vpa.act.task.make_task_env`).
    """
    problems = []
    floor = float(suite.constraints.get("min_distance", 0.0))
    for t in suite.tasks:
        try:
            with make_task_env(t) as env:
                d = env.distance(t.start_state, t.goal_state)
                if d < floor:
                    problems.append(f"{t.task_id}: start and goal {d:.3f} apart, below {floor}")
                if suite.constraints.get("wall_in_the_way") and not _wall_check(
                        env, np.asarray(t.start_state), np.asarray(t.goal_state)):
                    problems.append(f"{t.task_id}: the wall is not in the way")
        except SimError as exc:
            problems.append(f"{t.task_id}: {exc}")
    return problems


def check_unseen(suite: Suite, dataset: str | Path) -> list[str]:
    """Every way a suite's tasks were seen by a dataset (empty: none).

    Checks that no task's ``reset_seed`` is the seed of a recorded episode, and (when the
    tasks carry ``obstacles_xy_m``) that no task's obstacle placement was recorded.
    """
    from vpa.log.dataset import list_episodes
    from vpa.log.reader import EpisodeReader

    seeds: set[int] = set()
    layouts: set[tuple[float, ...]] = set()
    for path in list_episodes(dataset):
        facts = EpisodeReader(path).facts
        seeds.add(int(facts.seed))
        xy = facts.env_params.get("obstacles_xy_m")
        if xy:
            layouts.add(_layout(xy))
    problems = []
    for t in suite.tasks:
        if t.reset_seed in seeds:
            problems.append(f"{t.task_id}: reset_seed {t.reset_seed} was used in {dataset}")
        xy = t.env_params.get("obstacles_xy_m")
        if xy and _layout(xy) in layouts:
            problems.append(f"{t.task_id}: its obstacle placement was recorded in {dataset}")
    return problems


def _layout(xy: list[list[float]]) -> tuple[float, ...]:
    return tuple(round(float(v), 6) for pair in xy for v in pair)
