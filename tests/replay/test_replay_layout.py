"""The layout, read back from the saved ``.rrd``: what a person sees when the viewer opens."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support.replay_kit import Rrd, distance_at, frame, read_rrd, write_execution

from vpa.constants import STREAM_EXECUTION, TOPIC_GOAL_IMAGE, TOPIC_PLAN_IMAGE
from vpa.errors import ReplayError
from vpa.log import EpisodeFacts, EpisodeWriter
from vpa.replay import ReplayConfig, replay
from vpa.replay.blueprint import Focus, make_blueprint, short_ids
from vpa.replay.index import read_index
from vpa.replay.layout import MIN_IMAGE_SHARE

METHODS = ("vpa", "vpa+final", "vpa+graph", "vpa+graph+final", "inverse-only", "vpa:hand")
MAX_TITLE = 32  # characters: a view's title must fit its column


def _suite(folder: Path, tasks: int = 3, methods: tuple[str, ...] = METHODS) -> list[str]:
    """Executions the way `vpa eval` names them: <task>-<method slug>, task and method facts."""
    folder.mkdir(exist_ok=True)
    ids = []
    for t in range(tasks):
        for k, method in enumerate(methods):
            eid = f"block-wall-{t:03d}-{method.replace('+', '-').replace(':', '-')}"
            planless = method == "inverse-only"
            write_execution(folder, eid, steps=6 + 2 * k, replan_at=() if planless else (0,),
                            waypoints=5, seed=t, task=f"block-wall-{t:03d}", method=method,
                            done=True)
            ids.append(eid)
    return ids


def _root(eid: str) -> str:
    return f"/episodes/execution/{eid}"


def _top_tabs(rrd: Rrd) -> list[str]:
    root = rrd.tree[rrd.root]
    return [rrd.tree[c].name for c in root.contents]


def test_the_opening_view_is_one_task_its_methods_side_by_side(tmp_path: Path,
                                                               rrd_out: Path) -> None:
    ids = _suite(tmp_path / "runs")
    replay(ReplayConfig(paths=(tmp_path / "runs",), save=rrd_out))
    rrd = read_rrd(rrd_out)
    # One top-level tab per task: the last task is two clicks away, not eighteen.
    assert _top_tabs(rrd) == ["task 000", "task 001", "task 002"]
    opening = rrd.opening()
    shown = {e for e in ids if any(p.view.origin.startswith(_root(e) + "/") or
                                   p.view.origin == _root(e) for p in opening)}
    assert shown == {e for e in ids if e.startswith("block-wall-000-")}
    images = [p for p in opening if p.view.kind == "2D"]
    # the goal once, every method's executed frame, the planned ones' tracked waypoint
    assert len(images) == 1 + len(METHODS) + (len(METHODS) - 1)
    assert [p.view.name for p in images].count("goal") == 1
    for p in images:
        assert min(p.width, p.height) >= MIN_IMAGE_SHARE, p
    # the plots below are plots of distance alone and of the waypoint index alone
    plots = {p.view.name: p.view.contents for p in opening if p.view.kind == "TimeSeries"}
    assert all(c.endswith(("/distance", "/outcome/final_distance"))
               for c in plots["distance to goal (dot: the end)"])
    assert all(c.endswith("/plan/track/waypoint") for c in plots["tracked waypoint (index)"])


def test_a_tasks_methods_come_in_the_reports_order_not_the_files(tmp_path: Path,
                                                                  rrd_out: Path) -> None:
    folder = tmp_path / "runs"
    folder.mkdir()
    for k, method in enumerate(METHODS):  # file names in another order than the labels
        write_execution(folder, f"block-wall-000-{k}", steps=4, replan_at=(0,), waypoints=3,
                        seed=0, task="block-wall-000", method=method, done=True)
    replay(ReplayConfig(paths=(folder,), save=rrd_out))
    rrd = read_rrd(rrd_out)
    (task,) = rrd.tree[rrd.root].contents
    tabs = [rrd.tree[c].name for c in rrd.tree[task].contents]
    assert tabs[1:] == sorted(METHODS) == ["inverse-only", "vpa", "vpa+final", "vpa+graph",
                                           "vpa+graph+final", "vpa:hand"]


def test_names_are_short(tmp_path: Path, rrd_out: Path) -> None:
    ids = _suite(tmp_path / "runs", tasks=2)
    result = replay(ReplayConfig(paths=(tmp_path / "runs",), save=rrd_out))
    rrd = read_rrd(rrd_out)
    for name in [v.name for v in rrd.views] + rrd.containers:
        assert len(name) <= MAX_TITLE, name
        assert not any(e in name for e in ids), name
    # each execution's own tab is named by its method, inside its task's tab
    assert set(METHODS) <= set(rrd.containers)
    assert "000 · vpa" in {ep.title for ep in result.episodes}
    assert {ep.title for ep in result.episodes} >= {"001 · vpa+graph+final", "001 · vpa:hand"}


def test_every_execution_has_its_waypoint_index_and_outcome(tmp_path: Path,
                                                            rrd_out: Path) -> None:
    ids = _suite(tmp_path / "runs", tasks=1)
    result = replay(ReplayConfig(paths=(tmp_path / "runs",), save=rrd_out))
    rrd = read_rrd(rrd_out)
    by_id = {ep.episode_id: ep for ep in result.episodes}
    assert set(by_id) == set(ids)
    for eid, ep in by_id.items():
        root = _root(eid)
        last = ep.last_step
        assert rrd.steps(f"{root}/outcome") == [last]
        assert rrd.steps(f"{root}/outcome/final_distance") == [last]
        assert rrd.scalars(f"{root}/outcome/final_distance") == pytest.approx(
            [distance_at(last)])
        assert rrd.steps(f"{root}/status")[-1] == last
        if eid.endswith("inverse-only"):
            assert f"{root}/plan/track/waypoint" not in rrd.entities
            continue
        # a waypoint index at every step with an action, the plan's (0..4) then the goal's
        steps = rrd.steps(f"{root}/plan/track/waypoint")
        assert steps == list(range(min(last, 4)))
        assert rrd.steps(f"{root}/plan/image") == list(range(last))


def test_focus_opens_a_task_or_an_execution(tmp_path: Path, rrd_out: Path) -> None:
    ids = _suite(tmp_path / "runs", tasks=2, methods=("vpa", "inverse-only"))
    replay(ReplayConfig(paths=(tmp_path / "runs",), save=rrd_out))
    index = read_index(rrd_out)
    assert {ep.episode_id for ep in index.episodes} == set(ids)
    assert index.max_tabs == 16
    import rerun as rr

    for focus, want in ((Focus(task="block-wall-001"), "all methods"),
                        (Focus(episode=_root("block-wall-001-vpa")), "vpa")):
        out = tmp_path / f"focus-{want}.rrd"
        rec = rr.RecordingStream("vpa", recording_id=index.recording_id)
        rec.save(out)
        rec.send_blueprint(make_blueprint(index.episodes, index.max_tabs, focus))
        rec.flush()
        rec.disconnect()
        rrd = read_rrd(out)
        opening = rrd.opening()
        assert all(p.view.origin.startswith(_root("block-wall-001-")) or
                   p.view.origin == "/episodes/execution" for p in opening)
        if want == "vpa":
            assert {p.view.name for p in opening} >= {"executed", "tracked waypoint", "goal"}


def test_a_replay_without_index_is_refused(tmp_path: Path) -> None:
    import rerun as rr

    out = tmp_path / "bare.rrd"
    rec = rr.RecordingStream("vpa")
    rec.save(out)
    rec.log("x", rr.Scalars(1.0))
    rec.flush()
    rec.disconnect()
    with pytest.raises(ReplayError, match="no replay index"):
        read_index(out)


def test_a_plan_under_review_walks_through_its_waypoints(tmp_path: Path,
                                                         rrd_out: Path) -> None:
    facts = EpisodeFacts(episode_id="plan-7", stream=STREAM_EXECUTION, domain="block-wall",
                         source="plan", image_shape=(16, 16, 3))
    with EpisodeWriter(tmp_path, facts) as ep:
        ep.image(0, frame(0))
        ep.image(0, frame(999), TOPIC_GOAL_IMAGE)
        ep.event(0, "replan", {"plan": 1})
        for i in range(4):
            ep.image(0, frame(50 + i), TOPIC_PLAN_IMAGE)
            ep.plan_latent(0, 1, i, np.zeros(2, np.float32))
        for k in range(2):
            ep.plan_score(0, k, "score", float(k))
    result = replay(ReplayConfig(paths=(ep.path,), save=rrd_out))
    rrd = read_rrd(rrd_out)
    root = "/episodes/execution/plan-7"
    assert rrd.steps(f"{root}/plan/image") == [0, 1, 2, 3]
    assert rrd.steps(f"{root}/plan/strip") == [0]
    assert rrd.steps(f"{root}/status") == [0, 1, 2, 3]
    (table,) = [t[0] for t in rrd.column(f"{root}/plan/scores", "TextDocument:text")]
    assert "| ▶ **1** | **1** |" in table and "| 0 | 0 |" in table
    assert _top_tabs(rrd) == ["plan · plan-7"]
    images = [p for p in rrd.opening() if p.view.kind == "2D"]
    assert {p.view.name for p in images} >= {"start", "waypoint (step = index)", "goal"}
    assert all(min(p.width, p.height) >= MIN_IMAGE_SHARE for p in images)
    assert result.episodes[0].outcome == "review"
    (line,) = [t[0] for t in rrd.column(f"{root}/outcome", "TextLog:text")]
    assert "plan under review" in line


def test_a_dataset_opens_on_an_overview_of_its_episodes(tmp_dataset: Path, make_episode,
                                                        rrd_out: Path) -> None:
    for i in range(12):
        make_episode(tmp_dataset, stream="labelled", steps=3, episode_id=f"bw-random-{i:04d}")
    replay(ReplayConfig(paths=(tmp_dataset,), save=rrd_out, max_tabs=6))
    rrd = read_rrd(rrd_out)
    assert _top_tabs(rrd) == ["overview", "0000", "0001", "0002", "0003", "0004"]
    images = [p for p in rrd.opening() if p.view.kind == "2D"]
    assert len(images) == 12 and {p.view.name for p in images} == {f"{i:04d}" for i in
                                                                  range(12)}
    assert all(min(p.width, p.height) >= MIN_IMAGE_SHARE for p in images)


@pytest.mark.parametrize(("ids", "want"), [
    (["bw-0001", "bw-0002"], ["0001", "0002"]),
    (["a", "b"], ["a", "b"]),
    (["rope_12", "rope_13"], ["12", "13"]),
    (["only-one"], ["only-one"]),
    (["x-1", "x-1a"], ["1", "1a"]),
])
def test_short_ids_drop_the_shared_prefix(ids: list[str], want: list[str]) -> None:
    assert [short_ids(ids)[i] for i in ids] == want
