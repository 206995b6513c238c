"""The main job end to end at debug scale: every stage runs, the outputs are what they say,
and a second run reuses everything."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vpa.errors import RunMismatchError, SpecError
from vpa.evaluate.report import executions_folder
from vpa.experiments.demo import DemoConfig, run_demo
from vpa.log.dataset import list_episodes
from vpa.log.reader import EpisodeReader


def test_demo_end_to_end_and_reuse(tmp_path: Path) -> None:
    cfg = DemoConfig(dataset=str(tmp_path / "data"), runs=str(tmp_path / "runs"), labelled=4,
                     observation=4, epochs_cigan=1, epochs_inverse=1, epochs_classifier=1,
                     cigan_steps_per_epoch=2, tasks=2, replay_tasks=1, preset="debug")
    out = run_demo(cfg)
    assert out["dataset"]["episodes"] == {"labelled": 4, "observation": 4}
    for name in ("cigan", "inverse", "tracker", "classifier"):
        assert (Path(out["models"][name]) / "checkpoints" / "last.pt").is_file()
    tracker = json.loads((Path(out["models"]["tracker"]) / "config.json").read_text())
    assert tracker["cigan_images"] == "both" and tracker["cigan_model"] == out["models"]["cigan"]
    executions = list_episodes(executions_folder(tmp_path / "runs" / "eval"))
    facts = [EpisodeReader(p).facts.extra for p in executions]
    methods = sorted(f["method"] for f in facts)
    assert methods == ["inverse-only"] * 2 + ["vpa"] * 8  # vpa[+graph][+final]
    for f in facts:  # VPA tracks with the tracker, from G's image of the observation
        assert f["act_config"]["reconstruct_observation"] == "on"
        assert f["models"]["inverse"]["path"] == str(Path(out["models"]["tracker"]).resolve())
        assert f["models"]["goal_inverse"]["path"] == str(Path(out["models"]["inverse"]).resolve())
    report = json.loads(Path(out["report"]["json"]).read_text())
    assert "block-wall" in json.dumps(report)
    assert "`inverse-only` | 2 |" in out["markdown"] and "`vpa` | 2 |" in out["markdown"]
    assert "`vpa+final` | 2 |" in out["markdown"]
    assert "`vpa+graph+final` | 2 |" in out["markdown"]
    assert Path(out["rrd"]).is_file() and Path(out["rrd"]).stat().st_size > 0
    mtimes = {p: p.stat().st_mtime_ns for p in executions}
    again = run_demo(cfg)
    assert again["markdown"] == out["markdown"]
    assert {p: p.stat().st_mtime_ns for p in executions} == mtimes
    # An earlier demo's model of other settings (a preset default changed since): one clear
    # error naming what to delete, never a silent reuse and never a half-loaded model.
    saved = tmp_path / "runs" / "cigan" / "config.json"
    old = json.loads(saved.read_text())
    old["lr"] = old["lr"] * 2
    saved.write_text(json.dumps(old))
    with pytest.raises(RunMismatchError, match=r"earlier demo's cigan, trained with other "
                                               r"settings; delete .*cigan to train it again"):
        run_demo(cfg)
    old["lr"] = old["lr"] / 2  # the demo's own settings again
    saved.write_text(json.dumps(old))
    # an earlier demo's evaluation of other settings: the same kind of line
    ev = tmp_path / "runs" / "eval" / "eval.json"
    ev.write_text(json.dumps({**json.loads(ev.read_text()), "seed": 7}))
    with pytest.raises(SpecError, match=r"earlier demo's evaluation, run with other settings; "
                                        r"delete .*eval to evaluate again"):
        run_demo(cfg)
