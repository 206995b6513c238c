"""tools/screenshot_replay.py: the shots it plans, the focused copies it serves, the PNGs.

The PNGs themselves need Chromium and take minutes (``viewer`` marker, ``make test-viewer``);
the rest runs in the default suite.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from support.replay_kit import read_rrd, write_execution
from support.tool_kit import load_tool

from vpa.replay import ReplayConfig, replay
from vpa.replay.blueprint import Focus

shots = load_tool("screenshot_replay")


def _replay(tmp_path: Path) -> Path:
    runs = tmp_path / "runs"
    runs.mkdir()
    for method, steps in (("vpa", 8), ("inverse-only", 6)):
        write_execution(runs, f"t-003-{method}", steps=steps,
                        replan_at=() if method == "inverse-only" else (0,), waypoints=5,
                        task="t-003", method=method, done=True)
    out = tmp_path / "r.rrd"
    replay(ReplayConfig(paths=(runs,), save=out))
    return out


def test_free_ports_are_never_reruns_default(monkeypatch: pytest.MonkeyPatch) -> None:
    ports = iter([9876, 9876, 40123])

    class FakeSocket:
        def __init__(self, *_: object) -> None:
            self.port = next(ports)

        def __enter__(self) -> FakeSocket:
            return self

        def __exit__(self, *_: object) -> None:
            return None

        def bind(self, _: object) -> None:
            return None

        def getsockname(self) -> tuple[str, int]:
            return ("127.0.0.1", self.port)

    monkeypatch.setattr(shots.socket, "socket", FakeSocket)
    assert shots.free_port() == 40123


def test_the_shots_of_a_replay(tmp_path: Path) -> None:
    plan = shots.plan_shots(_replay(tmp_path))
    assert [s.name for s in plan] == ["opening", "task-early", "task-late", "detail"]
    assert plan[0].focus is None
    assert plan[1].focus == Focus(task="t-003") and (plan[1].step, plan[2].step) == (1, 7)
    assert plan[3].focus == Focus(episode="/episodes/execution/t-003-vpa")


def test_a_focused_copy_ends_at_the_step_and_opens_the_view(tmp_path: Path) -> None:
    rrd = _replay(tmp_path)
    out = tmp_path / "copy.rrd"
    shots.focused_copy(rrd, out, Focus(episode="/episodes/execution/t-003-vpa"), 3)
    src, copy = read_rrd(rrd), read_rrd(out)
    assert copy.recording_id == src.recording_id
    for entity in src.entities:
        want = [s for s in src.steps(entity) if s <= 3]
        assert copy.steps(entity) == want, entity
    assert copy.static == src.static
    opening = {p.view.name for p in copy.opening()}
    assert {"executed", "tracked waypoint", "goal"} <= opening
    assert not any(p.view.origin.startswith("/episodes/execution/t-003-inverse")
                   for p in copy.opening())


def test_a_missing_file_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="no such file"):
        shots.main([str(tmp_path / "nope.rrd"), "--out", str(tmp_path)])


@pytest.mark.viewer
@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium")
def test_the_opening_view_is_drawn(tmp_path: Path) -> None:
    import cv2

    rrd = _replay(tmp_path)
    assert shots.main([str(rrd), "--out", str(tmp_path / "png"), "--only", "opening",
                       "--size", "1200x800"]) == 0
    image = cv2.imread(str(tmp_path / "png" / "opening.png"))
    assert image is not None and image.shape == (800, 1200, 3)
    # the frames are drawn: the test frames' colours, not a blank or welcome page
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 500
