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
