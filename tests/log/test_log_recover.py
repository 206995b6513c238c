"""``vpa recover``: crashed recordings become valid episodes; nothing is ever overwritten."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from vpa.cli import main
from vpa.constants import STATUS_COMPLETE, STATUS_RECOVERED, TOPIC_IMAGE, TOPIC_STATE
from vpa.errors import LogReadError, LogWriteError
from vpa.log import EpisodeFacts, EpisodeReader, EpisodeWriter
from vpa.log.container import McapFile
from vpa.log.recover import recover, recover_partial
from vpa.log.scan import scan


def _messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    s = scan(path, allow_truncated=True)
    return [(s.topic_of(m.channel_id), m.sequence, m.log_time, m.data) for m in s.messages]


def test_killed_recorder_keeps_every_flushed_message(tmp_dataset: Path, make_episode,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """Snapshot the partial mid-recording (what a SIGKILL leaves) and recover the snapshot."""
    written: list[tuple[str, int, int]] = []
    flushed_at: list[int] = []
    real_flush = McapFile.flush

    def counting_flush(self: McapFile) -> None:
        real_flush(self)
        flushed_at.append(len(written))

    monkeypatch.setattr(McapFile, "flush", counting_flush)
    facts = EpisodeFacts(episode_id="killed", stream="labelled", domain="block-wall",
                         source="sim", action_names=("dx_m", "dy_m"), state_names=("x", "y"),
                         image_shape=(16, 16, 3), seed=4)
    w = EpisodeWriter(tmp_dataset, facts, spec_text="k = 2\n", flush_every=3).open()
    partial = tmp_dataset / "killed.mcap.partial"
    snapshot = b""
    for t in range(20):
        now = 10_000 + t
        written.append((TOPIC_IMAGE, t, now))
        w.image(t, make_episode.frame(t), log_time_ns=now)
        written.append((TOPIC_STATE, t, now))
        w.state(t, [t, -t], log_time_ns=now)
        if t == 13:
            snapshot = partial.read_bytes()
            flushed = flushed_at[-1]
    w.abort()
    partial.write_bytes(snapshot)  # the process died at step 13: this is what the disk holds

    r = recover_partial(partial)
    assert r.episode == tmp_dataset / "killed.mcap" and not partial.exists()
    assert (r.messages, r.dropped) == (flushed, 0) and 0 < flushed < 28
    got = [(topic, step, t) for topic, step, t, _ in _messages(r.episode)]
    assert got == written[:flushed]
    ep = EpisodeReader(r.episode)
    assert ep.status == STATUS_RECOVERED and ep.facts == facts and ep.spec_text == "k = 2\n"
    steps, frames = ep.frames()
    for t, frame in zip(steps, frames, strict=True):
        np.testing.assert_array_equal(frame, make_episode.frame(int(t)))
    status = ep.metadata["vpa.status"][-1]
    assert status["messages"] == str(flushed) and status["steps"] == str(r.steps)
    assert r.steps == max(s for _, s, _ in written[:flushed]) + 1
    assert status["recovered_from"] == "killed.mcap.partial"


@pytest.mark.parametrize("stream", ["labelled", "observation", "execution"])
def test_aborted_writer_recovers_everything(tmp_dataset: Path, make_episode, stream: str) -> None:
    partial = make_episode(tmp_dataset, stream=stream, steps=6, finish=False)
    before = _messages(partial)
    episode = recover(partial)
    assert episode.name == partial.name.removesuffix(".partial") and not partial.exists()
    assert _messages(episode) == before and len(before) >= 6
    ep = EpisodeReader(episode)
    assert ep.status == STATUS_RECOVERED and ep.steps == 6 and not ep.truncated
    assert ep.facts.stream == stream
    assert sorted(os.listdir(tmp_dataset)) == [episode.name]  # no temporary file left behind


def test_died_before_header(tmp_dataset: Path, make_episode) -> None:
    empty = tmp_dataset / "a.mcap.partial"
    empty.write_bytes(b"")
    with pytest.raises(LogReadError, match=r"empty file; the recording died before it wrote its "
                                           r"vpa\.episode header, so nothing is recoverable"):
        recover(empty)
    data = make_episode(tmp_dataset, episode_id="b").read_bytes()
    (tmp_dataset / "b.mcap").unlink()
    header_only = tmp_dataset / "b.mcap.partial"
    header_only.write_bytes(data[:8 + 9 + 30])  # magic + header, cut inside the facts record
    with pytest.raises(LogReadError, match=r"no vpa\.episode record; .*nothing is recoverable"):
        recover(header_only)
    assert empty.exists() and header_only.exists()
    assert sorted(os.listdir(tmp_dataset)) == ["a.mcap.partial", "b.mcap.partial"]


def test_not_a_partial(tmp_dataset: Path, make_episode) -> None:
    path = make_episode(tmp_dataset)
    with pytest.raises(LogReadError, match=r"not a \.mcap\.partial file"):
        recover(path)
    with pytest.raises(LogReadError, match="no such file"):
        recover(tmp_dataset / "missing.mcap.partial")


def test_leftover_from_a_crash_inside_publish(tmp_dataset: Path, make_episode) -> None:
    episode = make_episode(tmp_dataset, episode_id="left")
    before = episode.read_bytes()
    partial = tmp_dataset / "left.mcap.partial"
    os.link(episode, partial)  # publish() had linked, then the process died before unlink
    with pytest.raises(LogWriteError, match=r"a leftover: left\.mcap already exists, is a "
                                            r"complete episode .*--force-remove-leftover"):
        recover(partial)
    assert partial.exists()
    r = recover_partial(partial, force_remove_leftover=True)
    assert r.action == "removed-leftover" and r.episode == episode
    assert not partial.exists() and episode.read_bytes() == before
    assert EpisodeReader(episode).status == STATUS_COMPLETE


def test_leftover_from_a_crash_inside_recover(tmp_dataset: Path, make_episode,
                                              tmp_path: Path) -> None:
    partial = make_episode(tmp_dataset, episode_id="rec", finish=False)
    keep = tmp_path / "copy"
    shutil.copyfile(partial, keep)
    episode = recover(partial)
    recovered = episode.read_bytes()
    shutil.copyfile(keep, partial)  # as if recover died after publishing, before unlink
    with pytest.raises(LogWriteError, match="a leftover"):
        recover(partial)
    assert recover_partial(partial, force_remove_leftover=True).action == "removed-leftover"
    assert not partial.exists() and episode.read_bytes() == recovered


def test_refuses_to_overwrite_a_different_episode(tmp_dataset: Path, make_episode) -> None:
    partial = make_episode(tmp_dataset, episode_id="x", steps=3, finish=False)
    other = make_episode(tmp_dataset / "..", episode_id="x", steps=5)
    final = tmp_dataset / "x.mcap"
    other.rename(final)  # another recording took the name
    before = (partial.read_bytes(), final.read_bytes())
    for force in (False, True):
        with pytest.raises(LogWriteError, match=r"x\.mcap already exists and holds a different "
                                                r"recording than x\.mcap\.partial"):
            recover(partial, force_remove_leftover=force)
    assert (partial.read_bytes(), final.read_bytes()) == before


def test_refuses_when_the_final_name_is_not_an_episode(tmp_dataset: Path, make_episode) -> None:
    partial = make_episode(tmp_dataset, episode_id="y", finish=False)
    final = tmp_dataset / "y.mcap"
    final.write_bytes(b"something else")
    with pytest.raises(LogWriteError, match=r"y\.mcap already exists but is not a complete MCAP"):
        recover(partial, force_remove_leftover=True)
    assert final.read_bytes() == b"something else" and partial.exists()


def test_temporary_files_of_a_killed_recovery_do_not_block(tmp_dataset: Path,
                                                           make_episode) -> None:
    partial = make_episode(tmp_dataset, episode_id="z", finish=False)
    for name in ("z.mcap.recovering.partial", "z.mcap.recovering"):
        (tmp_dataset / name).write_bytes(b"half")  # what a SIGKILL inside recover leaves
    r = recover_partial(partial)
    assert r.action == "recovered" and EpisodeReader(r.episode).steps == 4
    assert sorted(os.listdir(tmp_dataset)) == ["z.mcap"]


def test_a_running_recovery_is_not_raced(tmp_dataset: Path, make_episode) -> None:
    import fcntl

    partial = make_episode(tmp_dataset, episode_id="w", finish=False)
    with partial.open("rb") as held:
        fcntl.flock(held.fileno(), fcntl.LOCK_EX)  # another `vpa recover` of it
        with pytest.raises(LogWriteError, match=r"another `vpa recover` of it is running"):
            recover(partial)
    assert sorted(os.listdir(tmp_dataset)) == ["w.mcap.partial"]
    assert recover(partial) == tmp_dataset / "w.mcap"


def test_a_partial_without_a_step_is_left_alone(tmp_dataset: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    facts = EpisodeFacts(episode_id="none", stream="labelled", domain="d", source="sim",
                         image_shape=(16, 16, 3))
    w = EpisodeWriter(tmp_dataset, facts, spec_text=None).open()
    w.event(0, "reset", {"seed": 1})
    w.abort()  # died after the header and the reset event, before the first frame
    partial = tmp_dataset / "none.mcap.partial"
    before = partial.read_bytes()
    assert main(["recover", str(partial)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"vpa recover: error: {partial}: holds no step (no complete "
                   "/observation/image message of 1 complete messages), so nothing is recoverable; "
                   "the partial is left as it is (delete it if the recording is of no use)")
    assert sorted(os.listdir(tmp_dataset)) == ["none.mcap.partial"]
    assert partial.read_bytes() == before


def test_cli_recovers_a_folder(tmp_dataset: Path, make_episode,
                               capsys: pytest.CaptureFixture[str]) -> None:
    make_episode(tmp_dataset, episode_id="done")
    make_episode(tmp_dataset, episode_id="p1", steps=3, finish=False)
    make_episode(tmp_dataset, episode_id="p2", steps=4, stream="observation", finish=False)
    os.link(tmp_dataset / "done.mcap", tmp_dataset / "done.mcap.partial")
    rc = main(["recover", "--json", str(tmp_dataset)])
    out, err = capsys.readouterr()
    assert rc == 2  # the leftover needs --force-remove-leftover
    result = json.loads(out)
    assert {Path(r["episode"]).name: (r["action"], r["steps"]) for r in result["recovered"]} == {
        "p1.mcap": ("recovered", 3), "p2.mcap": ("recovered", 4)}
    assert [Path(f["partial"]).name for f in result["failed"]] == ["done.mcap.partial"]
    assert err.count("\n") == 1 and "leftover" in err
    assert main(["recover", "--force-remove-leftover", str(tmp_dataset)]) == 0
    out, _ = capsys.readouterr()
    assert "removed leftover" in out
    assert sorted(os.listdir(tmp_dataset)) == ["done.mcap", "p1.mcap", "p2.mcap"]
    assert main(["recover", str(tmp_dataset)]) == 0
    assert "nothing to recover" in capsys.readouterr().out


_KILL_AT = r"""
import os, signal, sys
import vpa.log.container as container
import vpa.log.recover as recover
partial, point = sys.argv[1], sys.argv[2]
def die():
    os.kill(os.getpid(), signal.SIGKILL)
if point == "writing":  # the temporary .recovering.partial is half written
    flush = container.McapFile.flush
    container.McapFile.flush = lambda self: (flush(self), die())
elif point == "written":  # the temporary file is finished as <id>.mcap.recovering
    close = container.McapFile.close
    container.McapFile.close = lambda self: (close(self), die())
elif point == "linked":  # <id>.mcap is linked, the temporary name not yet removed
    recover.publish = lambda a, b: (os.link(a, b), die())
elif point == "published":  # <id>.mcap is published, the partial not yet removed
    publish = recover.publish
    recover.publish = lambda a, b: (publish(a, b), die())
recover.recover(partial)
"""


@pytest.mark.parametrize("point", ["writing", "written", "linked", "published"])
def test_sigkill_during_recover_never_blocks_the_next(tmp_dataset: Path, make_episode,
                                                      point: str) -> None:
    """A real SIGKILL at each stage of a recovery; the next `vpa recover` finishes the job."""
    import subprocess
    import sys

    partial = make_episode(tmp_dataset, episode_id="k", steps=400, finish=False)
    proc = subprocess.run([sys.executable, "-c", _KILL_AT, str(partial), point],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == -9, proc.stderr
    left = sorted(os.listdir(tmp_dataset))
    assert len(left) >= 2 and "k.mcap.partial" in left  # the kill landed mid-recovery
    force = ["--force-remove-leftover"] if point in ("linked", "published") else []
    assert main(["recover", *force, str(partial)]) == 0
    assert sorted(os.listdir(tmp_dataset)) == ["k.mcap"]
    ep = EpisodeReader(tmp_dataset / "k.mcap")
    assert (ep.status, ep.steps) == (STATUS_RECOVERED, 400)


def test_a_renamed_partial_is_refused(tmp_dataset: Path, make_episode) -> None:
    partial = make_episode(tmp_dataset, episode_id="orig", finish=False)
    moved = partial.rename(tmp_dataset / "other.mcap.partial")
    with pytest.raises(LogReadError, match=r"episode_id 'orig' differs from the file name; "
                                           r"rename it orig\.mcap\.partial"):
        recover(moved)
    assert sorted(os.listdir(tmp_dataset)) == ["other.mcap.partial"]
