"""``vpa info``: any MCAP file, a vpa episode, a dataset folder with good and bad files."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.writer import Writer

from vpa.cli import main
from vpa.log.inspect import inspect_folder
from vpa.log.recover import recover

STEP_NS = 100_000_000  # the factory's step period


def _json(args: list[str], capsys: pytest.CaptureFixture[str], rc: int = 0) -> dict:
    assert main(["info", "--json", *args]) == rc
    out, _ = capsys.readouterr()
    return json.loads(out)


def test_episode_file(tmp_dataset: Path, make_episode,
                      capsys: pytest.CaptureFixture[str]) -> None:
    path = make_episode(tmp_dataset, stream="execution", steps=6, domain="rope", flush_every=2)
    info = _json([str(path)], capsys)
    assert info["episode"] == {"id": "execution-rope-s0-n6", "stream": "execution",
                               "domain": "rope", "source": "sim", "status": "complete",
                               "steps": 6, "frames": 6}
    assert (info["profile"], info["library"]) == ("ros2", "vpa 0.1.0")
    assert info["complete"] and info["chunked"] and info["layout"]["chunks"] >= 3
    assert info["layout"]["compression"] == ["lz4"] and info["layout"]["summary"]
    types = {c["topic"]: (c["message_type"], c["messages"]) for c in info["channels"]}
    assert types == {
        "/observation/image": ("sensor_msgs/msg/CompressedImage", 6),
        "/observation/context": ("sensor_msgs/msg/CompressedImage", 1),
        "/goal/image": ("sensor_msgs/msg/CompressedImage", 1),
        "/plan/image": ("sensor_msgs/msg/CompressedImage", 6),
        "/action": ("vpa_msgs/msg/Action", 5), "/state": ("vpa_msgs/msg/State", 6),
        "/event": ("vpa_msgs/msg/Event", 2), "/plan/latent": ("vpa_msgs/msg/PlanLatent", 6),
        "/plan/score": ("vpa_msgs/msg/PlanScore", 2)}
    assert info["message_count"] == sum(n for _, n in types.values())
    assert info["schema_count"] == 6
    assert info["end_ns"] - info["start_ns"] == 5 * STEP_NS and info["duration_s"] == 0.5
    assert [a["name"] for a in info["attachments"]] == ["recorder_spec.toml"]
    assert info["metadata"] == ["vpa.episode", "vpa.status"]
    assert info["size_bytes"] == path.stat().st_size


def test_episode_file_as_text(tmp_dataset: Path, make_episode,
                              capsys: pytest.CaptureFixture[str]) -> None:
    path = make_episode(tmp_dataset, stream="observation", steps=3, compression="none")
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "stream observation, domain two-block" in out and "status complete, 3 steps" in out
    assert "chunked: 1 chunk (none)" in out
    assert re.search(r"\n +1 +/observation/image +sensor_msgs/msg/CompressedImage +cdr +3\n", out)
    assert "metadata (2) vpa.episode, vpa.status" in out


def test_partial_file_is_described_not_refused(tmp_dataset: Path, make_episode,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    partial = make_episode(tmp_dataset, steps=4, finish=False)
    info = _json([str(partial)], capsys)
    assert info["partial"] and not info["complete"]
    assert info["episode"]["status"] == "partial" and info["episode"]["steps"] == 4
    assert main(["info", str(partial)]) == 0
    assert "run `vpa recover" in capsys.readouterr().out


def _folder(tmp_dataset: Path, make_episode) -> None:
    make_episode(tmp_dataset, stream="labelled", steps=4, domain="two-block", seed=1)
    make_episode(tmp_dataset, stream="labelled", steps=6, domain="block-wall", seed=2)
    make_episode(tmp_dataset, stream="observation", steps=5, domain="rope", seed=3)
    recover(make_episode(tmp_dataset, stream="execution", steps=3, domain="rope", finish=False))
    make_episode(tmp_dataset, stream="labelled", steps=7, domain="rope", seed=9, finish=False)
    (tmp_dataset / "dead.mcap.partial").write_bytes(b"")
    (tmp_dataset / "garbage.mcap").write_bytes(b"\x00" * 100)
    (tmp_dataset / "lfs.mcap").write_bytes(
        b"version https://git-lfs.github.com/spec/v1\noid sha256:00ff\nsize 99\n")
    (tmp_dataset / "notes.txt").write_text("ignored")
    (tmp_dataset / "index").mkdir()


def test_folder_summary(tmp_dataset: Path, make_episode,
                        capsys: pytest.CaptureFixture[str]) -> None:
    _folder(tmp_dataset, make_episode)
    info = _json([str(tmp_dataset)], capsys, rc=1)  # bad files make the exit code non-zero
    assert [Path(r["path"]).name for r in info["episodes"]] == [
        "execution-rope-s0-n3.mcap", "labelled-block-wall-s2-n6.mcap",
        "labelled-two-block-s1-n4.mcap", "observation-rope-s3-n5.mcap"]
    assert info["totals"]["episodes"] == 4 and info["totals"]["steps"] == 3 + 6 + 4 + 5
    assert info["by_stream"]["labelled"]["episodes"] == 2
    assert info["by_stream"]["labelled"]["steps"] == 10
    assert {k: v["episodes"] for k, v in info["by_domain"].items()} == {
        "block-wall": 1, "rope": 2, "two-block": 1}
    sizes = sum((tmp_dataset / Path(r["path"]).name).stat().st_size for r in info["episodes"])
    assert info["totals"]["size_bytes"] == sizes
    assert [Path(p).name for p in info["recovered"]] == ["execution-rope-s0-n3.mcap"]
    partials = {Path(p["path"]).name: p for p in info["partials"]}
    assert partials["labelled-rope-s9-n7.mcap.partial"]["recoverable"] is True
    assert partials["labelled-rope-s9-n7.mcap.partial"]["steps"] == 7
    assert partials["dead.mcap.partial"]["recoverable"] is False
    assert "empty file" in partials["dead.mcap.partial"]["error"]
    bad = {Path(b["path"]).name: b["error"] for b in info["bad"]}
    assert set(bad) == {"garbage.mcap", "lfs.mcap"}
    assert "Git LFS pointer" in bad["lfs.mcap"] and "not an MCAP file" in bad["garbage.mcap"]
    # a partial is never data: the 7-step partial is not in any total
    assert all(r["steps"] != 7 for r in info["episodes"])


def test_folder_as_text(tmp_dataset: Path, make_episode,
                        capsys: pytest.CaptureFixture[str]) -> None:
    _folder(tmp_dataset, make_episode)
    assert main(["info", str(tmp_dataset)]) == 1
    out, err = capsys.readouterr()
    assert out.startswith(f"dataset {tmp_dataset}: 4 episodes, 18 steps")
    assert "\nby stream\n" in out and "\nby domain\n" in out
    assert "recovered (1, rebuilt from partials; counted above)" in out
    assert "partials (2, unfinished recordings, not data" in out
    assert "bad files (2, not counted)\n  garbage.mcap: not an MCAP file" in out
    assert err == f"vpa info: 2 bad file(s) in {tmp_dataset}\n"


def test_foreign_mcap_in_a_folder_is_bad(tmp_dataset: Path, make_episode) -> None:
    make_episode(tmp_dataset)
    with open(tmp_dataset / "foreign.mcap", "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="other")
        w.add_message(w.register_channel("/x", "json", 0), 1, b"{}", 1)
        w.finish()
    info = inspect_folder(tmp_dataset)
    assert len(info.episodes) == 1
    assert [(Path(b.path).name, "not a vpa episode" in b.error) for b in info.bad] == [
        ("foreign.mcap", True)]


@pytest.mark.parametrize("setup", ["empty_dir", "missing", "only_other_files"])
def test_nothing_to_describe_is_one_line(tmp_path: Path, setup: str,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "d"
    if setup != "missing":
        target.mkdir()
    if setup == "only_other_files":
        (target / "readme.txt").write_text("x")
    assert main(["info", str(target)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert ("no such file" if setup == "missing" else "no episodes here") in err


def test_real_process_on_a_truncated_file(tmp_dataset: Path, make_episode) -> None:
    path = make_episode(tmp_dataset, steps=8, flush_every=2)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    proc = subprocess.run([sys.executable, "-m", "vpa", "info", str(path)], capture_output=True,
                          text=True, timeout=120, check=False,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "cut short or corrupt after" in proc.stderr and "vpa recover" in proc.stderr


def test_malformed_episode_record(tmp_dataset: Path, make_episode,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_dataset / "odd.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="hand")
        w.add_metadata("vpa.episode", {"episode_id": "odd", "stream": "dreams", "domain": "d",
                                       "source": "s"})
        w.finish()
    assert main(["info", str(path)]) == 1
    out = capsys.readouterr().out
    assert "episode     unreadable:" in out and "stream 'dreams' is not one of" in out
    make_episode(tmp_dataset)
    info = _json([str(tmp_dataset)], capsys, rc=1)
    assert [Path(b["path"]).name for b in info["bad"]] == ["odd.mcap"]
    assert "malformed" in info["bad"][0]["error"] and info["totals"]["episodes"] == 1
