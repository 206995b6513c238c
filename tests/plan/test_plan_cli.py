"""``vpa plan``: a plan is a log (a reviewable execution-stream episode)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support.plan_kit import Kit

from vpa.cli import main
from vpa.constants import TOPIC_GOAL_IMAGE, TOPIC_IMAGE, TOPIC_PLAN_IMAGE
from vpa.log import EpisodeReader
from vpa.plan.plan_log import read_plan_file
from vpa.plan.start_goal import load_image_source


def _episode(kit: Kit, n: int) -> Path:
    return sorted(kit.dataset.glob("block-wall-labelled-*.mcap"))[n]


def test_plan_file_holds_start_goal_plan_and_provenance(
        kit: Kit, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    start, goal = _episode(kit, 0), _episode(kit, 1)
    out = tmp_path / "p.mcap"
    code = main(["plan", "--model", f"{kit.cigan},{kit.inverse},{kit.classifier}",
                 "--start", f"{start}:3", "--goal", str(goal), "--out", str(out),
                 "--planner", "interpolate", "--waypoints", "5", "--samples", "3",
                 "--set", "encode.restarts=2",
                 "--set", "encode.steps=2", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["path"] == str(out) and summary["waypoints"] == 5
    ep = EpisodeReader(out)
    assert ep.facts.source == "plan" and ep.facts.stream == "execution"
    assert ep.topics[TOPIC_IMAGE] == 1 and ep.topics[TOPIC_PLAN_IMAGE] == 6
    extra = ep.facts.extra
    assert extra["plan"]["config"]["encode"]["restarts"] == 2
    assert set(extra["models"]) == {"cigan", "inverse", "classifier"}
    assert extra["models"]["cigan"]["index_hash"]
    src = load_image_source(f"{start}:3")
    assert src.state is not None and extra["start"]["step"] == 3
    assert extra["start"]["state"] == src.state.tolist()
    np.testing.assert_array_equal(ep.frames()[1][0], src.image)
    np.testing.assert_array_equal(ep.frames(TOPIC_GOAL_IMAGE)[1][0],
                                  load_image_source(str(goal), default_last=True).image)
    pf = read_plan_file(out)
    plan = pf.result.plan
    assert plan.latents.shape == (6, 4) and plan.images.shape == (6, 64, 64, 3)
    assert plan.scores["score"] == pytest.approx(summary["scores"]["score"])
    np.testing.assert_allclose(plan.latents[0], extra["plan"]["encoding"]["start"]["latent"],
                               rtol=1e-6)
    # the same command again would overwrite: refused
    assert main(["plan", "--model", str(kit.cigan), "--start", str(start), "--goal", str(goal),
                 "--out", str(out), "--set", "encode.steps=1"]) == 2
    assert "exists" in capsys.readouterr().err


def test_plan_file_replays(kit: Kit, tmp_path: Path) -> None:
    from vpa.replay import ReplayConfig, replay

    out = tmp_path / "p.mcap"
    assert main(["plan", "--model", str(kit.cigan), "--start", str(_episode(kit, 2)),
                 "--goal", str(_episode(kit, 3)), "--out", str(out), "--waypoints", "3",
                 "--samples", "2", "--set", "encode.steps=1"]) == 0
    result = replay(ReplayConfig(paths=(out,), save=tmp_path / "p.rrd"))
    assert (tmp_path / "p.rrd").stat().st_size > 0
    (ep,) = result.episodes
    assert ep.plan_frames == 4 and ep.goal_frames == 1 and ep.frames == 1
    assert ep.replans == 1 and not ep.warnings


def test_plan_errors_are_one_line(kit: Kit, tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "--model", str(kit.cigan), "--start", str(tmp_path / "nope.png"),
                 "--goal", str(_episode(kit, 0)), "--out", str(tmp_path / "p.mcap")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["plan", "--model", str(kit.inverse), "--start", str(_episode(kit, 0)),
                 "--goal", str(_episode(kit, 0)), "--out", str(tmp_path / "p.mcap")]) == 2
    assert "not a CIGAN" in capsys.readouterr().err
