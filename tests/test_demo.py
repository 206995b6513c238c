"""``vpa demo`` (experiments/demo.toml) end to end at debug scale: the headline first, the
table, every output where it says, and a second run that reuses everything."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support.plan_kit import one_thread

from vpa.cli import main
from vpa.evaluate.report import executions_folder
from vpa.experiments.demo import demo_out
from vpa.log.dataset import list_episodes
from vpa.log.reader import EpisodeReader


def test_demo_end_to_end_and_reuse(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo"
    args = ["demo", "--preset", "debug", "--out", str(out), "--json"]
    with one_thread():
        assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["headline"][0].startswith("block-wall: VPA [graph] + final approach")
    assert "(`vpa+graph+final`) succeeds in" in summary["headline"][0]
    assert any("in the paper" in line and "`vpa`" in line for line in summary["headline"])
    for name in ("cigan", "inverse", "tracker", "classifier"):
        assert (Path(summary["models"][name]) / "checkpoints" / "last.pt").is_file()
    tracker = json.loads((Path(summary["models"]["tracker"]) / "config.json").read_text())
    assert tracker["cigan_images"] == "both" and tracker["symmetries"] == "d4"
    assert tracker["cigan_model"] == summary["models"]["cigan"]
    executions = list_episodes(executions_folder(out / "eval"))
    facts = [EpisodeReader(p).facts.extra for p in executions]
    assert sorted(f["method"] for f in facts) == ["inverse-only"] * 2 + ["vpa"] * 8
    for f in facts:  # VPA tracks with the tracker, from G's image of the observation
        assert f["act_config"]["reconstruct_observation"] in (True, "on")
        assert f["models"]["inverse"]["path"] == str(Path(summary["models"]["tracker"]).resolve())
        assert f["models"]["goal_inverse"]["path"] == str(
            Path(summary["models"]["inverse"]).resolve())
    md = summary["markdown"]
    for label in ("vpa+graph+final", "vpa+graph", "vpa+final", "vpa", "inverse-only"):
        assert f"`{label}` | 2 |" in md
    assert Path(summary["rrd"]).is_file() and Path(summary["rrd"]).stat().st_size > 0
    mtimes = {p: p.stat().st_mtime_ns for p in executions}
    with one_thread():
        assert main(["demo", "--preset", "debug", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0] == summary["headline"][0]  # the best configuration first
    assert md in text
    assert {p: p.stat().st_mtime_ns for p in executions} == mtimes
    # the same folder with other settings: one line naming the key
    assert main(["demo", "--preset", "debug", "--out", str(out), "--tasks", "1",
                 "--set", "models.tracker.symmetries=none"]) == 2
    err = capsys.readouterr().err
    assert "(models.tracker.symmetries: 'd4' there, 'none' now)" in err
    assert len(err.strip().splitlines()) == 1


def test_demo_record_only(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "d"
    assert main(["demo", "--preset", "debug", "--out", str(out), "--record-only",
                 "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["datasets"]["main"]["episodes"] == {
        "recorders/block-wall-random-poke.toml": 4, "recorders/block-wall-human.toml": 4}
    assert len(list_episodes(out / "data" / "main")) == 8
    assert (out / "data" / "main" / "index").is_dir() and not (out / "models").exists()


def test_demo_default_folders() -> None:
    assert demo_out() == Path("runs/demo") and demo_out("debug") == Path("runs/demo-debug")


def test_demo_bad_tasks(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--tasks", "0"]) == 2
    assert "--tasks 0: must be >= 1" in capsys.readouterr().err
