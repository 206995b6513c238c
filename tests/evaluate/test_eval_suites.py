"""Suites: deterministic from their seed, the committed files regenerate, constraints hold."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vpa.act.task import Task, make_task_env
from vpa.errors import SpecError
from vpa.evaluate.suites import (
    SUITE_KINDS,
    SUITES_DIR,
    Suite,
    check_suite,
    check_unseen,
    load_suite,
    make_suite,
    segment_crosses_box,
    wall_in_the_way,
)


def _tasks(suite: Suite) -> list[dict]:
    return [t.to_dict() for t in suite.tasks]


@pytest.mark.parametrize("kind", sorted(SUITE_KINDS))
def test_committed_suite_regenerates_from_its_seed(kind: str) -> None:
    committed = load_suite(SUITES_DIR / f"{kind}.json")
    again = make_suite(kind, seed=committed.seed, tasks=len(committed.tasks))
    assert _tasks(again) == _tasks(committed)
    assert len(committed.tasks) == SUITE_KINDS[kind].tasks
    assert committed.kind == kind and all(t.suite == kind for t in committed.tasks)
    assert len({t.task_id for t in committed.tasks}) == len(committed.tasks)


def test_another_seed_gives_other_tasks() -> None:
    a, b = make_suite("two-block", seed=1, tasks=5), make_suite("two-block", seed=2, tasks=5)
    assert _tasks(a) == _tasks(make_suite("two-block", seed=1, tasks=5))
    assert all(x.start_state != y.start_state for x, y in zip(a.tasks, b.tasks, strict=True))


def test_two_block_tasks_are_not_solved_at_the_start() -> None:
    suite = load_suite("two-block")
    d = [np.linalg.norm(np.subtract(t.start_state, t.goal_state)) for t in suite.tasks]
    assert min(d) >= 0.5
    assert suite.constraints["min_distance"] == 0.5


def test_block_wall_has_the_wall_in_the_way_of_every_task() -> None:
    suite = load_suite("block-wall")
    assert len(suite.tasks) == 20
    assert all(wall_in_the_way(t) for t in suite.tasks)
    # the wall (vertical, at the centre): every start and goal on opposite sides of it
    assert all(np.sign(t.start_state[0]) != np.sign(t.goal_state[0]) for t in suite.tasks)
    assert check_suite(suite) == []


def test_check_suite_names_a_task_whose_wall_is_not_in_the_way() -> None:
    suite = load_suite("block-wall")
    t = suite.tasks[0]
    same_side = Task("bad", t.domain, t.env_params, (0.5, 0.5), (0.5, -0.3), suite=t.suite)
    broken = Suite(suite.name, suite.kind, suite.domain, suite.seed, (same_side,),
                   suite.constraints)
    assert check_suite(broken) == ["bad: the wall is not in the way"]


def test_segment_crosses_box() -> None:
    c, h = np.array([0.0, 0.0]), np.array([0.06, 0.3])
    assert segment_crosses_box(np.array([-0.5, 0.0]), np.array([0.5, 0.1]), c, h)
    assert not segment_crosses_box(np.array([-0.5, 0.5]), np.array([0.5, 0.5]), c, h)
    assert not segment_crosses_box(np.array([-0.5, 0.0]), np.array([-0.1, 0.0]), c, h)
    assert segment_crosses_box(np.array([0.0, -0.5]), np.array([0.0, 0.5]), c, h)  # vertical


@pytest.mark.parametrize("kind", ["rope-static", "rope-moving"])
def test_rope_tasks_rebuild_their_scene_from_the_file(kind: str) -> None:
    suite = load_suite(kind).head(4)
    assert check_suite(suite) == []
    layouts = set()
    for t in suite.tasks:
        with make_task_env(t) as env:
            assert env.distance(t.start_state, t.goal_state) >= 0.1
            layouts.add(json.dumps(env.params()["obstacles_xy_m"]))
    assert len(layouts) == (1 if kind == "rope-static" else 4)


def test_rope_moving_obstacles_are_unseen_by_the_recording(kits, tmp_path: Path) -> None:
    kit = kits("rope-moving")
    suite = load_suite("rope-moving")
    assert check_unseen(suite, kit.dataset) == []
    # a task built from a recorded episode's seed is caught
    from vpa.log import EpisodeReader
    from vpa.log.dataset import list_episodes

    facts = EpisodeReader(list_episodes(kit.dataset)[0]).facts
    t = suite.tasks[0]
    seen = Task("seen", t.domain, {"n_links": 20, "obstacles_xy_m": facts.env_params[
        "obstacles_xy_m"]}, t.start_state, t.goal_state, suite=t.suite, reset_seed=facts.seed)
    copy = Suite(suite.name, suite.kind, suite.domain, suite.seed, (seen,), suite.constraints)
    problems = check_unseen(copy, kit.dataset)
    assert len(problems) == 2 and "reset_seed" in problems[0] and "placement" in problems[1]


def test_load_suite_by_name_path_and_errors(tmp_path: Path) -> None:
    s = make_suite("block-wall", seed=5, tasks=2)
    path = s.save(tmp_path / "bw.json")
    assert _tasks(load_suite(path)) == _tasks(s)
    assert load_suite("block-wall").seed == SUITE_KINDS["block-wall"].seed
    with pytest.raises(SpecError, match="no such suite file or suite kind"):
        load_suite("three-block")
    (tmp_path / "x.json").write_text(json.dumps({"tasks": []}))
    with pytest.raises(SpecError, match="not a suite file"):
        load_suite(tmp_path / "x.json")
    with pytest.raises(SpecError, match="unknown suite kind"):
        make_suite("three-block")
    assert len(s.head(1).tasks) == 1 and s.head(0) is s
