"""``vpa act``: seeded tasks, task files, and executing a reviewed plan file."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from support.plan_kit import Kit

from vpa.act import sample_task
from vpa.cli import main
from vpa.log import EpisodeReader
from vpa.log.dataset import list_episodes


def test_act_on_seeded_tasks_and_a_task_file(kit: Kit, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "runs"
    assert main(["act", "--domain", "block-wall", "--seed", "0:2", "--model", f",{kit.inverse}",
                 "--method", "inverse-only", "--max-steps", "4", "--out", str(out),
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert len(report["results"]) == 2 and len(list_episodes(out)) == 2
    ids = sorted(EpisodeReader(p).facts.extra["task"]["task_id"] for p in list_episodes(out))
    assert ids == ["block-wall-seed0", "block-wall-seed1"]
    task_file = tmp_path / "t.json"
    task_file.write_text(json.dumps({"tasks": [sample_task("block-wall", 7).to_dict()]}))
    assert main(["act", "--domain", "block-wall", "--task", str(task_file), "--model",
                 f"{kit.cigan},{kit.inverse},{kit.classifier}", "--waypoints", "3",
                 "--samples", "2", "--set", "plan.encode.steps=1", "--out", str(out)]) == 0
    assert "block-wall-seed7: " in capsys.readouterr().out
    assert len(list_episodes(out)) == 3
    assert main(["act", "--domain", "block-wall", "--seed", "3", "--inverse", str(kit.inverse),
                 "--goal-inverse", str(kit.inverse), "--method", "inverse-only",
                 "--max-steps", "2", "--out", str(out / "goal")]) == 0
    (ep,) = list_episodes(out / "goal")
    assert set(EpisodeReader(ep).facts.extra["models"]) == {"inverse", "goal_inverse"}
    assert main(["act", "--domain", "two-block", "--task", str(task_file), "--model",
                 f",{kit.inverse}", "--out", str(out)]) == 2
    assert "not two-block tasks" in capsys.readouterr().err
    # a task whose start is its goal: one line, nothing run
    solved = sample_task("block-wall", 8).to_dict()
    solved["goal_state"] = solved["start_state"]
    task_file.write_text(json.dumps({"tasks": [solved]}))
    assert main(["act", "--domain", "block-wall", "--task", str(task_file), "--model",
                 f",{kit.inverse}", "--out", str(tmp_path / "solved")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the start is already within the goal radius" in err
    assert str(task_file) in err and not (tmp_path / "solved").exists()


def test_act_executes_a_reviewed_plan(kit: Kit, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    eps = sorted(kit.dataset.glob("block-wall-labelled-*.mcap"))
    plan = tmp_path / "p.mcap"
    assert main(["plan", "--model", str(kit.cigan), "--start", f"{eps[0]}:0",
                 "--goal", f"{eps[4]}:20", "--out", str(plan), "--waypoints", "4",
                 "--samples", "2", "--set", "encode.steps=1"]) == 0
    capsys.readouterr()
    out = tmp_path / "act"
    assert main(["act", "--domain", "block-wall", "--plan", str(plan), "--model",
                 f",{kit.inverse}", "--out", str(out), "--no-final-approach",
                 "--steps-per-waypoint", "1", "--json"]) == 0
    (r,) = json.loads(capsys.readouterr().out)["results"]
    ep = EpisodeReader(r["path"])
    assert ep.facts.extra["plan_file"] == str(plan)
    assert r["plans"] == 1 and r["steps"] <= 4
    src, run = EpisodeReader(plan), ep
    # the execution starts where the plan starts and tracks the reviewed plan's images
    assert (src.frames()[1][0] == run.frames()[1][0]).all()
    assert (src.frames("/plan/image")[1] == run.frames("/plan/image")[1]).all()
    # --final-approach: the steps left after the reviewed plan go to the real goal image
    assert main(["act", "--domain", "block-wall", "--plan", str(plan), "--model",
                 f",{kit.inverse}", "--out", str(tmp_path / "act-final"), "--max-steps", "7",
                 "--final-approach", "--json"]) == 0
    (r,) = json.loads(capsys.readouterr().out)["results"]
    assert r["reason"] == "success" or (r["steps"] == 7 and r["reason"] == "budget")
    assert EpisodeReader(r["path"]).facts.extra["act_config"]["final_approach"] is True
    image_plan = tmp_path / "img.mcap"
    png = tmp_path / "start.png"
    import cv2

    cv2.imwrite(str(png), src.frames()[1][0][:, :, ::-1])
    assert main(["plan", "--model", str(kit.cigan), "--start", str(png), "--goal",
                 str(eps[1]), "--out", str(image_plan), "--set", "encode.steps=1"]) == 0
    capsys.readouterr()
    assert main(["act", "--domain", "block-wall", "--plan", str(image_plan), "--model",
                 f",{kit.inverse}", "--out", str(out)]) == 2
    assert "no ground-truth state" in capsys.readouterr().err


@pytest.mark.parametrize(("args", "match"), [
    (["--set", "plan.bogus=1"], r"plan: unknown key\(s\) 'bogus'; valid keys here: planner, "),
    (["--set", "bogus=1"], r"act config: unknown key\(s\) 'bogus'; valid keys here: method, "),
    (["--max-steps", "-2"], r"act config: max_steps must be >= 1, got -2$"),
    (["--samples", "0"], r"plan config: samples must be >= 1, got 0$"),
    (["--set", "plan.alpha=nan"], r"plan: alpha must be a finite number, got nan$"),
    (["--set", "plan.graph.redraw_retries=-1"], r"graph: redraw_retries must be >= 0, got -1$"),
    (["--planner", "dijkstra"], r"planner 'dijkstra' is not one of interpolate, astar, graph"),
    (["--set", "max_steps"], r"--set 'max_steps': expected KEY=VALUE"),
    (["--threads", "-2"], r"compute config: threads must be >= 0, got -2$"),
    (["--device", "tpu"], r"compute config: device 'tpu' is not one of cpu, cuda, auto$"),
])
def test_a_bad_setting_is_one_line_before_anything_loads(
        args: list[str], match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "act"
    assert main(["act", "--domain", "block-wall", "--seed", "0", "--inverse",
                 str(tmp_path / "no-such-run"), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vpa act: error: ") and err.count("\n") == 1
    assert re.search(match, err.strip()), err
    assert not out.exists()


def test_act_refuses_a_reversed_seed_range(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "act"
    assert main(["act", "--domain", "block-wall", "--seed", "5:2", "--inverse",
                 str(tmp_path / "run"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == ("vpa act: error: --seed '5:2': the range A:B holds seeds A..B-1, so B must "
                   "be greater than A (e.g. 5:6)\n")
    assert not out.exists()


def test_act_refuses_a_plan_that_starts_at_its_goal(kit: Kit, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    ep = sorted(kit.dataset.glob("block-wall-labelled-*.mcap"))[0]
    plan = tmp_path / "p.mcap"
    assert main(["plan", "--model", str(kit.cigan), "--start", f"{ep}:0", "--goal", f"{ep}:0",
                 "--out", str(plan), "--waypoints", "2", "--samples", "1",
                 "--set", "encode.steps=1"]) == 0
    capsys.readouterr()
    out = tmp_path / "act"
    assert main(["act", "--domain", "block-wall", "--plan", str(plan), "--model",
                 f",{kit.inverse}", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the start is already within the goal radius" in err
    assert not out.exists()
