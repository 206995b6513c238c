"""The recorder run and ``vpa record``: worker processes, summaries, stopping cleanly."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from support.record_kit import content, our_stderr, run_vpa

from vpa.errors import LogReadError
from vpa.log.dataset import list_episodes, list_partials
from vpa.log.reader import EpisodeReader
from vpa.log.recover import recover
from vpa.record.recorder import record
from vpa.record.spec import RecorderSpec


def test_workers_do_not_change_the_data(tmp_path: Path,
                                        tiny_spec: Callable[..., RecorderSpec]) -> None:
    spec = tiny_spec(domain="block-wall", episodes=5, steps=4, seed=3)
    one = record(spec, tmp_path / "one", workers=1, progress=False)
    two = record(spec, tmp_path / "two", workers=2, progress=False)
    assert one.episode_ids == two.episode_ids
    assert len(one.episode_ids) == 5
    for eid in one.episode_ids:
        assert content(tmp_path / "one" / f"{eid}.mcap") == content(
            tmp_path / "two" / f"{eid}.mcap")
    assert (two.episodes, two.transitions, two.frames, two.workers) == (5, 20, 25, 2)
    assert two.size_bytes == sum(p.stat().st_size for p in list_episodes(tmp_path / "two"))
    assert list_partials(tmp_path / "two") == []


def test_worker_errors_reach_the_caller(tmp_path: Path,
                                        tiny_spec: Callable[..., RecorderSpec]) -> None:
    from vpa.errors import LogWriteError, SpecError

    spec = tiny_spec(episodes=2, steps=2)
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(LogWriteError, match=r"cannot create the dataset folder"):
        record(spec, blocker / "sub", workers=2, progress=False)
    with pytest.raises(SpecError, match=r"--workers 0: must be >= 1"):
        record(spec, tmp_path / "x", workers=0, progress=False)


def test_cli_record_prints_a_json_summary(tmp_path: Path,
                                          write_spec: Callable[..., Path]) -> None:
    spec = write_spec("cli-spec", domain="two-block", policy="human", episodes=2, steps=3)
    run = run_vpa("record", spec, "--json", "--episodes", "3", "--seed", "4", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    folder = tmp_path / "datasets" / "two-block"  # the default: datasets/<domain>
    assert summary["folder"] == str(Path("datasets") / "two-block")
    assert (tmp_path / summary["folder"]).resolve() == folder.resolve()
    assert (summary["episodes"], summary["transitions"], summary["stream"]) == (
        3, 9, "observation")
    assert summary["seed"] == 4 and summary["requested"] == 3
    assert summary["bytes"] == sum(p.stat().st_size for p in list_episodes(folder))
    assert summary["transitions_per_s"] > 0 and summary["seconds"] > 0
    assert summary["episode_ids"] == [f"two-block-observation-s4-e{i:05d}" for i in range(3)]
    ep = EpisodeReader(folder / f"{summary['episode_ids'][0]}.mcap")
    assert ep.facts.extra["overrides"] == {"episodes": 3, "seed": 4}
    human = run_vpa("record", spec, "--out", tmp_path / "h", "--no-progress")
    assert human.returncode == 0
    assert "2/2 observation episodes of two-block" in human.stdout
    assert f"vpa info {tmp_path / 'h'}" in human.stdout


@pytest.mark.parametrize(("args", "message"), [
    (["--workers", "0"], r"vpa record: error: --workers 0: must be >= 1"),
    (["--workers", "100000"], r"vpa record: error: --workers 100000: at most \d+ \(4 per CPU "
                              r"core\) on this machine"),
    (["--episodes", "0"], r"vpa record: error: .*: --episodes 0: must be in \[1, 1000000\]"),
    (["--episodes", str(10**20)],
     r"vpa record: error: .*: --episodes 100000000000000000000: must be in \[1, 1000000\]"),
])
def test_cli_record_errors_are_one_line(args: list[str], message: str, tmp_path: Path,
                                        write_spec: Callable[..., Path]) -> None:
    run = run_vpa("record", write_spec(), "--out", tmp_path / "o", *args)
    assert run.returncode == 2
    assert re.fullmatch(message + r"\n", our_stderr(run.stderr)), run.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("params", "message"), [
    ("table_size_m = 1e308", r"table_size_m=1e\+308"),
    ('wall_x_m = "left"', r"wall_x_m='left'"),
])
def test_cli_record_physical_parameter_out_of_range(params: str, message: str, tmp_path: Path,
                                                    write_spec: Callable[..., Path]) -> None:
    spec = write_spec(params=params)
    run = run_vpa("record", spec, "--out", tmp_path / "o", "--no-progress")
    assert run.returncode == 2
    err = our_stderr(run.stderr)
    assert err.count("\n") == 1 and "Traceback" not in err
    assert re.search(rf"{re.escape(str(spec))}: source\.params: block-wall: .*{message}", err)
    assert not (tmp_path / "o").exists()


def test_cli_record_bad_spec_exits_2_naming_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[source]\ndomain = "moon"\n[policy]\nname = "human"\n'
                   "[record]\nepisodes = 1\nsteps_per_episode = 1\nseed = 0\n")
    run = run_vpa("record", bad, "--out", tmp_path / "o")
    assert run.returncode == 2
    assert our_stderr(run.stderr).count("\n") == 1
    assert f"{bad}: 1 problem: source.domain = 'moon': unknown domain; allowed:" in run.stderr
    assert not (tmp_path / "o").exists()


def _wait_for_episode(folder: Path, proc: subprocess.Popen[str], timeout: float = 30) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if folder.is_dir() and list_episodes(folder):
            return
        if proc.poll() is not None:
            raise AssertionError(f"recorder exited early: {proc.communicate()}")
        time.sleep(0.02)
    raise AssertionError("no episode appeared")


def _ctrl_c_as_in_a_terminal() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize(("sig", "workers"), [(signal.SIGINT, 1), (signal.SIGTERM, 1),
                                               (signal.SIGTERM, 2)])
def test_interrupt_keeps_finished_episodes_and_aborts_the_rest(
        sig: int, workers: int, tmp_path: Path, write_spec: Callable[..., Path]) -> None:
    # The rope: ~30 ms per step, so the signal lands inside an episode.
    spec = write_spec(domain="rope-static", episodes=50, steps=8)
    out = tmp_path / "out"
    # A test run started in the background (``cmd &``, CI) ignores SIGINT, and a child
    # inherits that (Python then leaves SIGINT ignored): restore Ctrl-C for the recorder.
    proc = subprocess.Popen([sys.executable, "-m", "vpa", "record", str(spec), "--out",
                             str(out), "--workers", str(workers), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_ctrl_c_as_in_a_terminal)
    _wait_for_episode(out, proc)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    summary = json.loads(stdout)
    assert summary["interrupted"] is True
    finished = list_episodes(out)
    assert 1 <= summary["episodes"] == len(finished) < 50, (summary, finished, stderr)
    for path in finished:
        ep = EpisodeReader(path)
        assert ep.status == "complete" and ep.steps == 9
    partials = list_partials(out)
    assert len(partials) <= workers
    for p in partials:
        if p.stat().st_size <= 1000:  # killed before its header
            continue
        try:
            recovered = recover(p)
        except LogReadError as exc:  # stopped before its first frame: left as it is
            assert "holds no step" in str(exc) and p.exists()
            continue
        assert EpisodeReader(recovered).status == "recovered"


def test_killed_parent_stops_its_workers(tmp_path: Path,
                                         write_spec: Callable[..., Path]) -> None:
    spec = write_spec(domain="rope-static", episodes=50, steps=8)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "vpa", "record", str(spec), "--out",
                             str(out), "--workers", "2"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    _wait_for_episode(out, proc)  # type: ignore[arg-type]
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    # Workers notice within a step (~30 ms) that their parent is gone and stop.
    time.sleep(1.0)
    names = sorted(p.name for p in out.iterdir())
    time.sleep(1.0)
    assert sorted(p.name for p in out.iterdir()) == names
    assert len(list_partials(out)) <= 2
    sizes = {p.name: p.stat().st_size for p in out.iterdir()}
    time.sleep(0.3)
    assert {p.name: p.stat().st_size for p in out.iterdir()} == sizes


def _workers_of(pid: int, timeout: float = 30) -> list[int]:
    """Pids of the spawned recorder workers of process ``pid`` (not the resource tracker)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        workers = [int(c) for c in children
                   if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]
        if len(workers) == 2:
            return workers
        time.sleep(0.05)
    raise AssertionError("workers did not start")


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_a_worker_killed_or_stopped_ends_the_run(sig: int, tmp_path: Path,
                                                 write_spec: Callable[..., Path]) -> None:
    spec = write_spec(domain="rope-static", episodes=50, steps=8)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "vpa", "record", str(spec), "--out",
                             str(out), "--workers", "2", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_episode(out, proc)
    os.kill(_workers_of(proc.pid)[0], sig)
    stdout, stderr = proc.communicate(timeout=30)
    if sig == signal.SIGKILL:  # a crash: an error, one line
        assert proc.returncode == 2
        assert re.search(r"vpa record: error: worker vpa-record-\d died \(exit code -9\); the "
                         r"episode it was recording stays \.partial", stderr), stderr
    else:  # told to stop: the run stops like on Ctrl-C
        assert proc.returncode == 130, stderr
        assert json.loads(stdout)["interrupted"] is True
    assert len(list_partials(out)) <= 2
    for path in list_episodes(out):
        assert EpisodeReader(path).status == "complete"
