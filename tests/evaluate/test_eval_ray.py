"""Evaluation on a local Ray instance: the in-process run's episodes and report."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from support.evalkit import TEST_ACT

from vpa.evaluate.run import EvalConfig, evaluate
from vpa.log.dataset import list_episodes, list_partials
from vpa.log.reader import EpisodeReader

pytestmark = pytest.mark.ray


def _config(kit: Any, out: Path) -> EvalConfig:
    return EvalConfig(suite="block-wall", methods=("vpa", "vpa:hand", "inverse-only"),
                      out=str(out), cigan=str(kit.cigan), inverse=str(kit.inverse),
                      classifier=str(kit.classifier), tasks=2, act=TEST_ACT, figure=False)


_TIMING = ("seconds", "sha256")  # wall times, and hashes of files that hold log times


def _numbers(value: Any) -> Any:
    """A report.json without its timing fields and the run folder's name."""
    if isinstance(value, dict):
        return {k: _numbers(v) for k, v in value.items()
                if k != "run" and not any(t in k for t in _TIMING)}
    if isinstance(value, list):
        return [_numbers(v) for v in value]
    return value


def _actions(path: Path) -> bytes:
    ep = EpisodeReader(path)
    return ep.actions()[1].tobytes() + ep.states()[1].tobytes()


def test_ray_evaluation_equals_the_local_one(kits: Any, tmp_path: Path,
                                             ray_backend: Any) -> None:
    kit = kits("block-wall")
    local = evaluate(_config(kit, tmp_path / "local"), progress=False)
    on_ray = evaluate(_config(kit, tmp_path / "ray"), progress=False, backend=ray_backend)
    assert on_ray.ran == local.ran == 8 and on_ray.skipped == 0
    report = json.loads((tmp_path / "ray" / "report.json").read_text())
    assert _numbers(report) == _numbers(json.loads((tmp_path / "local" / "report.json")
                                                   .read_text()))
    assert report["tables"], report  # something was compared
    names = [p.name for p in list_episodes(tmp_path / "local" / "executions")]
    assert [p.name for p in list_episodes(tmp_path / "ray" / "executions")] == names
    for name in names:
        assert (_actions(tmp_path / "ray" / "executions" / name)
                == _actions(tmp_path / "local" / "executions" / name))
    assert list_partials(tmp_path / "ray" / "executions") == []
    again = evaluate(_config(kit, tmp_path / "ray"), progress=False, backend=ray_backend)
    assert (again.ran, again.skipped) == (0, 8)  # resumable as in-process
