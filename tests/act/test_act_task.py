"""Tasks: JSON round trip, seeded sampling, rebuilding the scene."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vpa.act.task import Task, TaskList, make_task_env, sample_task
from vpa.errors import SimError, SpecError


def test_task_round_trips_through_json() -> None:
    t = sample_task("block-wall", 5, {"wall": "random"}, suite="smoke")
    again = Task.from_dict(json.loads(json.dumps(t.to_dict())))
    assert again == t
    assert t.task_id == "block-wall-seed5" and t.reset_seed == 5 and t.suite == "smoke"
    assert sample_task("block-wall", 5, {"wall": "random"}, suite="smoke") == t  # seeded
    with make_task_env(t) as env:
        assert env.distance(t.start_state, t.goal_state) >= env.success_threshold_m
        np.testing.assert_allclose(env.get_state(), t.start_state)
        assert env.goal is not None


def test_bad_tasks_are_refused() -> None:
    with pytest.raises(SpecError, match=r"unknown key\(s\) \['start'\]"):
        Task.from_dict({"task_id": "a", "domain": "block-wall", "start": [0, 0],
                        "start_state": [0, 0], "goal_state": [0.5, 0.5]})
    with pytest.raises(SpecError, match="start_state must be a non-empty list"):
        Task("a", "block-wall", {}, (), (0.0, 0.0))
    with pytest.raises(SpecError, match="a task file holds"):
        TaskList.from_json(3, "t.json")
    one = {"task_id": "a", "domain": "block-wall", "start_state": [0.5, 0.5],
           "goal_state": [-0.5, -0.5]}
    assert len(TaskList.from_json({"tasks": [one, {**one, "task_id": "b"}]}).tasks) == 2
    assert TaskList.from_json(one).tasks[0].env_params == {}


def test_scene_entries_are_checked_after_the_reset() -> None:
    with make_task_env(sample_task("block-wall", 1, {"wall": "random"})) as env:
        params = env.params()
    task = Task("t", "block-wall", params, (0.6, 0.6), (-0.6, -0.6), reset_seed=2)
    with pytest.raises(SimError, match="set the task's reset_seed"):
        make_task_env(task)
    with make_task_env(Task("t", "block-wall", params, (0.6, 0.6), (-0.6, -0.6),
                            reset_seed=1)) as env:
        assert env.params()["wall_center_x_m"] == params["wall_center_x_m"]


def test_seed_ranges_are_parsed_or_refused() -> None:
    from vpa.act.task import parse_seeds

    assert parse_seeds("3") == [3] and parse_seeds("2:5") == [2, 3, 4]
    for text, match in [("5:2", r"'5:2': the range A:B holds seeds A..B-1, so B must be greater "
                                r"than A \(e\.g\. 5:6\)"),
                        ("4:4", r"B must be greater than A"),
                        ("-1", r"seeds are >= 0"),
                        ("0:100000000", r"100000000 tasks; at most 10000 at once"),
                        ("a:b", r"expected S or A:B \(integers\)")]:
        with pytest.raises(SpecError, match=match):
            parse_seeds(text)


def test_a_task_solved_at_the_start_is_refused() -> None:
    from vpa.act.task import require_unsolved

    t = sample_task("block-wall", 5)
    require_unsolved(t)  # sampled tasks are never solved at step 0
    solved = Task(task_id="same", domain="block-wall", env_params={},
                  start_state=t.start_state, goal_state=t.start_state)
    with pytest.raises(SpecError, match=r"task 'same': the start is already within the goal "
                                        r"radius \(distance 0 < success threshold 0\.5\)"):
        require_unsolved(solved)
