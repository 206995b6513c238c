"""The main job end to end at debug scale: every stage runs, the outputs are what they say,
and a second run reuses everything."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vpa.demo import DemoConfig, run_demo
from vpa.errors import RunMismatchError
from vpa.evaluate.report import executions_folder
from vpa.log.dataset import list_episodes
from vpa.log.reader import EpisodeReader


def test_demo_end_to_end_and_reuse(tmp_path: Path) -> None:
    cfg = DemoConfig(dataset=str(tmp_path / "data"), runs=str(tmp_path / "runs"), labelled=4,
                     observation=4, epochs_cigan=1, epochs_inverse=1, epochs_classifier=1,
                     cigan_steps_per_epoch=2, tasks=2, replay_tasks=1, preset="debug")
    out = run_demo(cfg)
    assert out["dataset"]["episodes"] == {"labelled": 4, "observation": 4}
    for name in ("cigan", "inverse", "classifier"):
        assert (Path(out["models"][name]) / "checkpoints" / "last.pt").is_file()
    executions = list_episodes(executions_folder(tmp_path / "runs" / "eval"))
    methods = sorted(EpisodeReader(p).facts.extra["method"] for p in executions)
    assert methods == ["inverse-only"] * 2 + ["vpa"] * 8  # vpa[+graph][+final]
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
