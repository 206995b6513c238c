"""tools/oracle_plans.py: the true block-wall path goes around the wall in small hops."""

from __future__ import annotations

import itertools

import numpy as np
from support.tool_kit import ROOT, load_tool

from vpa.act.task import make_task_env
from vpa.evaluate.suites import load_suite, segment_crosses_box, wall_box


def test_oracle_path_avoids_the_wall_in_hops_no_longer_than_the_spacing() -> None:
    tool = load_tool("oracle_plans")
    suite = load_suite(ROOT / "suites/block-wall.json")
    for task in suite.tasks[:5]:
        with make_task_env(task) as env:
            center, half = wall_box(env)
            path = tool.oracle_path(task, env, 0.05, 0.2)
        assert np.allclose(path[0], task.start_state[:2])
        assert np.allclose(path[-1], task.goal_state[:2])
        hops = np.linalg.norm(np.diff(np.asarray(path), axis=0), axis=1)
        assert hops.max() <= 0.05 + 1e-9
        # the suite puts the wall across every straight start-goal line; the path goes round
        for a, b in itertools.pairwise(path):
            assert not segment_crosses_box(a, b, center, half)


def test_two_block_oracle_moves_one_block_at_a_time_without_passing_through() -> None:
    tool = load_tool("oracle_plans")
    suite = load_suite(ROOT / "suites/two-block.json")
    found = 0
    for task in suite.tasks[:10]:
        with make_task_env(task) as env:
            path = tool.two_block_path(task, env, 0.05)
            if path is None:
                continue
            found += 1
            for q in path:
                env.set_state(q)  # every state valid: no block inside the other
        assert np.allclose(path[0], task.start_state) and np.allclose(path[-1], task.goal_state)
        steps = np.abs(np.diff(np.asarray(path), axis=0))
        assert steps.max() <= 0.05 + 1e-9
        moving = steps > 1e-9
    assert not (moving[:, :2].any(1) & moving[:, 2:].any(1)).any()  # one block at a time
    assert found >= 5
