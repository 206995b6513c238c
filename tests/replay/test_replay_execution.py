"""Executions: the imagined plan beside the executed frames, replans, distance, scores."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support.replay_kit import distance_at, frame, read_rrd, write_execution

from vpa.constants import STREAM_EXECUTION, TOPIC_PLAN_IMAGE
from vpa.log import EpisodeFacts, EpisodeWriter
from vpa.log.schema import decode_png
from vpa.replay import ReplayConfig, replay

ROOT = "/episodes/execution/exec-0"


def test_the_tracked_waypoint_is_shown_at_every_step_until_the_replan(tmp_path: Path,
                                                                     rrd_out: Path) -> None:
    path, _ = write_execution(tmp_path, steps=10, replan_at=(0, 4), waypoints=6)
    result = replay(ReplayConfig(paths=(path,), save=rrd_out))
    rrd = read_rrd(rrd_out)

    plan = f"{ROOT}/plan/image"
    # Actions at steps 0..8: plan 0 (made at 0) tracks waypoints 1..4 at steps 0..3, plan 1
    # (made at 4) waypoints 1..5 at steps 4..8; step 9, the last, has no action.
    assert rrd.steps(plan) == list(range(9))
    assert rrd.timelines(plan) == rrd.timelines(f"{ROOT}/observation/image")
    expect = [(0, i) for i in range(1, 5)] + [(1, i) for i in range(1, 6)]
    assert rrd.scalars(f"{ROOT}/plan/track/plan") == [p for p, _ in expect]
    assert rrd.scalars(f"{ROOT}/plan/track/waypoint") == [i for _, i in expect]
    for step, blob in enumerate(rrd.column(plan, "EncodedImage:blob")):
        p, i = expect[step]
        np.testing.assert_array_equal(decode_png(bytes(blob[0]), 3), frame(100 * (p + 1) + i))
    assert rrd.rows(f"{ROOT}/goal/image") == 1

    # Distance to goal every step; the per-step 'distance' events stay out of the text log.
    assert rrd.steps(f"{ROOT}/distance") == list(range(10))
    assert rrd.scalars(f"{ROOT}/distance") == pytest.approx([distance_at(t) for t in range(10)])
    texts = [t[0] for t in rrd.column(f"{ROOT}/events", "TextLog:text")]
    levels = [lv[0] for lv in rrd.column(f"{ROOT}/events", "TextLog:level")]
    assert texts[:2] == ["replan → plan 0", "replan → plan 1"]
    assert texts[2].startswith("success") and len(texts) == 3
    assert levels == ["WARN", "WARN", "INFO"]
    assert rrd.steps(f"{ROOT}/events") == [0, 4, 9]

    # One score table per planning step: every candidate, the adopted plan marked.
    tables = [t[0] for t in rrd.column(f"{ROOT}/plan/scores", "TextDocument:text")]
    assert rrd.steps(f"{ROOT}/plan/scores") == [0, 4] and len(tables) == 2
    assert "plan 0 chosen" in tables[0] and "| ▶ **0** | **1** |" in tables[0]
    assert "| 100 | 5 |" in tables[0] and "| 101 | 6 |" in tables[0]
    assert "| ▶ **1** | **2** |" in tables[1] and "| 110 | 5 |" in tables[1]

    ep = result.episodes[0]
    assert (ep.plans, ep.replans, ep.plan_frames, ep.distances, ep.scores) == (
        (0, 1), 2, 9, 10, 6)
    assert ep.outcome == "unfinished" and ep.last_step == 9  # no 'done' event
    assert not ep.warnings


def test_steps_per_waypoint_and_the_goal_after_the_plan(tmp_path: Path, rrd_out: Path) -> None:
    # Two steps per waypoint, one plan of waypoints 0..3 made at 0: waypoint 1 at steps 0-1,
    # 2 at 2-3, 3 at 4-5; from step 6 the plan is passed and the goal is what is tracked.
    path, _ = write_execution(tmp_path, steps=9, replan_at=(0,), waypoints=4,
                              steps_per_waypoint=2, done=True)
    result = replay(ReplayConfig(paths=(path,), save=rrd_out))
    rrd = read_rrd(rrd_out)
    assert rrd.steps(f"{ROOT}/plan/image") == list(range(8))
    assert rrd.steps(f"{ROOT}/plan/track/waypoint") == list(range(6))
    assert rrd.scalars(f"{ROOT}/plan/track/waypoint") == [1, 1, 2, 2, 3, 3]
    blobs = rrd.column(f"{ROOT}/plan/image", "EncodedImage:blob")
    for step in (6, 7):
        np.testing.assert_array_equal(decode_png(bytes(blobs[step][0]), 3), frame(999))
    # Every waypoint in one strip from the plan's step; the tracked one boxed at each step.
    assert rrd.steps(f"{ROOT}/plan/strip") == [0]
    assert rrd.steps(f"{ROOT}/plan/strip/tracked") == list(range(6))
    labels = [v[0] for v in rrd.column(f"{ROOT}/plan/strip/tracked", "Boxes2D:labels")]
    assert labels == ["waypoint 1", "waypoint 1", "waypoint 2", "waypoint 2", "waypoint 3",
                      "waypoint 3"]
    # The end: an outcome line and the final distance at the last step; the status says so.
    assert rrd.steps(f"{ROOT}/outcome") == [8]
    (line,) = [t[0] for t in rrd.column(f"{ROOT}/outcome", "TextLog:text")]
    assert "✔ success at step 8" in line and f"{distance_at(8):.3f}" in line
    assert rrd.steps(f"{ROOT}/outcome/final_distance") == [8]
    assert rrd.scalars(f"{ROOT}/outcome/final_distance") == pytest.approx([distance_at(8)])
    status = [t[0] for t in rrd.column(f"{ROOT}/status", "TextDocument:text")]
    assert rrd.steps(f"{ROOT}/status") == list(range(9))
    assert status[0].startswith("step 0 · tracking waypoint 1 of 3 (plan 0)")
    assert status[6].startswith("step 6 · plan passed: acting toward the goal image")
    assert status[8].startswith("✔ success at step 8")
    ep = result.episodes[0]
    assert (ep.outcome, ep.reason, ep.last_step) == ("success", "success", 8)
    assert ep.final_distance == pytest.approx(distance_at(8))


def test_plan_images_logged_per_step_stay_at_their_steps(tmp_dataset: Path, make_episode,
                                                         rrd_out: Path) -> None:
    # The shared factory logs one plan image + latent (plan 0, index t) at every step t.
    path = make_episode(tmp_dataset, stream="execution", steps=5)
    replay(ReplayConfig(paths=(path,), save=rrd_out))
    rrd = read_rrd(rrd_out)
    root = f"/episodes/execution/{path.name.removesuffix('.mcap')}"
    assert rrd.steps(f"{root}/plan/image") == [0, 1, 2, 3, 4]
    blobs = rrd.column(f"{root}/plan/image", "EncodedImage:blob")
    np.testing.assert_array_equal(decode_png(bytes(blobs[3][0]), 3), make_episode.frame(503))
    assert rrd.rows(f"{root}/goal/image") == 1 and rrd.rows(f"{root}/context/image") == 1


def test_plan_images_without_latents_fall_back_to_image_order(tmp_path: Path,
                                                              rrd_out: Path) -> None:
    facts = EpisodeFacts(episode_id="bare", stream=STREAM_EXECUTION, domain="x", source="act",
                         image_shape=(16, 16, 3))
    with EpisodeWriter(tmp_path, facts) as ep:
        for t in range(4):
            ep.image(t, frame(t))
        ep.event(1, "replan", {"plan": 7})
        for i in range(3):
            ep.image(1, frame(50 + i), TOPIC_PLAN_IMAGE)
    result = replay(ReplayConfig(paths=(ep.path,), save=rrd_out))
    rrd = read_rrd(rrd_out)
    assert rrd.steps("/episodes/execution/bare/plan/image") == [1, 2, 3]
    assert rrd.scalars("/episodes/execution/bare/plan/track/plan") == [7, 7, 7]
    assert any("no matching /plan/latent" in w for w in result.episodes[0].warnings)


def test_executions_of_a_task_are_compared_on_one_timeline(tmp_path: Path,
                                                          rrd_out: Path) -> None:
    folder = tmp_path / "runs"
    folder.mkdir()
    write_execution(folder, "exec-a", steps=6, replan_at=(0, 3), seed=1, task="wall-007",
                    method="vpa")
    write_execution(folder, "exec-b", steps=8, replan_at=(0,), seed=2, task="wall-007",
                    method="vpa+final")
    result = replay(ReplayConfig(paths=(folder,), save=rrd_out))
    rrd = read_rrd(rrd_out)

    for eid, n in (("exec-a", 6), ("exec-b", 8)):
        root = f"/episodes/execution/{eid}"
        assert rrd.steps(f"{root}/observation/image") == list(range(n))
        assert rrd.steps(f"{root}/distance") == list(range(n))
        assert rrd.timelines(f"{root}/plan/image") == {"step", "log_time"}
    assert rrd.scalars("/episodes/execution/exec-a/plan/track/plan") == [0] * 3 + [1] * 2
    # exec-b's plan (waypoints 0..5) is passed at step 5: the goal is tracked at step 6.
    assert rrd.scalars("/episodes/execution/exec-b/plan/track/plan") == [0] * 7
    assert rrd.scalars("/episodes/execution/exec-b/plan/track/waypoint") == [1, 2, 3, 4, 5]

    assert "task 007" in rrd.containers and "all methods" in rrd.containers
    distance_views = [v for v in rrd.views if v.name.startswith("distance to goal (")]
    assert len(distance_views) == 1
    assert sorted(distance_views[0].contents) == [
        f"+ /episodes/execution/{e}/{part}" for e in ("exec-a", "exec-b")
        for part in ("distance", "outcome/final_distance")]
    for eid, label in (("exec-a", "vpa"), ("exec-b", "vpa+final")):
        names = {v.name for v in rrd.views if v.origin.startswith(f"/episodes/execution/{eid}")}
        assert {label, f"{label} · waypoint", f"{label} · status", "executed",
                "tracked waypoint"} <= names
    assert [ep.title for ep in result.episodes] == ["007 · vpa", "007 · vpa+final"]
    assert result.tabs == 2


def test_what_the_tracker_saw_is_shown_beside_the_frames(tmp_path: Path, rrd_out: Path) -> None:
    path, _ = write_execution(tmp_path, steps=6, replan_at=(0,), waypoints=6, tracker=True)
    result = replay(ReplayConfig(paths=(path,), save=rrd_out))
    rrd = read_rrd(rrd_out)
    seen = f"{ROOT}/tracker/image"
    assert rrd.steps(seen) == list(range(6))
    for step, blob in enumerate(rrd.column(seen, "EncodedImage:blob")):
        np.testing.assert_array_equal(decode_png(bytes(blob[0]), 3), frame(500 + step))
    assert result.episodes[0].tracker_frames == 6
    (tmp_path / "plain").mkdir()
    plain, _ = write_execution(tmp_path / "plain", steps=6, replan_at=(0,), waypoints=6)
    assert replay(ReplayConfig(paths=(plain,), save=rrd_out)).episodes[0].tracker_frames == 0
