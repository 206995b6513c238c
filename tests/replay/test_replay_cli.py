"""``vpa replay``: output, JSON, one-line errors, and the --spawn code paths (no display here)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support.replay_kit import read_rrd, write_execution

from vpa.cli import main
from vpa.replay import recording


def test_json_result_describes_the_saved_file(tmp_path: Path, rrd_out: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    write_execution(tmp_path, "exec-0", steps=5)
    rc = main(["replay", str(tmp_path), "--save", str(rrd_out), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert out["output"] == str(rrd_out) and out["timelines"] == ["step", "log_time"]
    # the waypoint tracked at each step with an action (0..3): plan 0's waypoints 1..4
    assert out["frames"] == 5 and out["episodes"][0]["plan_frames"] == 4
    assert out["episodes"][0]["root"] == "/episodes/execution/exec-0"
    rrd = read_rrd(rrd_out)
    assert rrd.recording_id == out["recording_id"]
    assert set(out["episodes"][0]["entities"]) == rrd.entities


def test_plain_output_and_warnings_on_stderr(tmp_dataset: Path, make_episode, rrd_out: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    make_episode(tmp_dataset, stream="labelled", steps=3, episode_id="ok")
    make_episode(tmp_dataset, stream="labelled", steps=3, episode_id="cut", finish=False)
    rc = main(["replay", str(tmp_dataset), "--save", str(rrd_out)])
    cap = capsys.readouterr()
    assert rc == 0
    assert cap.out.startswith(f"{rrd_out}: 1 episode(s) (1 labelled), 3 frames")
    assert "vpa replay: warning:" in cap.err and "cut.mcap.partial" in cap.err


@pytest.mark.parametrize("args", [
    ["missing-folder"],
    ["{empty}"],
    ["{empty}", "--episodes", "x"],
])
def test_errors_are_one_line_exit_2(tmp_path: Path, rrd_out: Path, args: list[str],
                                    capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    argv = ["replay", *(a.format(empty=empty) for a in args), "--save", str(rrd_out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("vpa replay: error: ") and err.count("\n") == 1
    assert "Traceback" not in err


def test_neither_save_nor_spawn_is_refused(tmp_dataset: Path, make_episode,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    make_episode(tmp_dataset, stream="observation", steps=2)
    assert main(["replay", str(tmp_dataset)]) == 2
    assert "give --save OUT.rrd, --spawn, or both" in capsys.readouterr().err


def test_spawn_streams_to_the_viewer(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    # Rerun's own test hook: with _RERUN_TEST_FORCE_SAVE set, spawn() starts no viewer and
    # every stream goes to that file, so what the viewer would receive can be read back.
    write_execution(tmp_path, "exec-0", steps=4)
    forced = tmp_path / "forced.rrd"
    monkeypatch.setenv("_RERUN_TEST_FORCE_SAVE", str(forced))
    rc = main(["replay", str(tmp_path / "exec-0.mcap"), "--spawn", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["output"] is None and out["spawned"] is True
    rrd = read_rrd(forced)
    assert rrd.rows("/episodes/execution/exec-0/observation/image") == 4
    assert any(v.name == "tracked waypoint" for v in rrd.views)


def test_spawn_with_save_opens_the_finished_file(tmp_path: Path, rrd_out: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    write_execution(tmp_path, "exec-0", steps=3)
    opened: list[int] = []

    def fake_viewer(path: Path) -> None:  # the file is complete when the viewer opens it
        opened.append(read_rrd(path).rows("/episodes/execution/exec-0/observation/image"))

    monkeypatch.setattr(recording, "open_viewer", fake_viewer)
    assert main(["replay", str(tmp_path), "--save", str(rrd_out), "--spawn"]) == 0
    assert opened == [3]
