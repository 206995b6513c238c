"""Which episodes a replay takes, and bad input: one clear error or a partial view + warning."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.writer import Writer
from support.replay_kit import read_rrd, write_execution

from vpa.constants import META_EPISODE, META_STATUS
from vpa.errors import ReplayError
from vpa.log import EpisodeFacts
from vpa.log.container import McapFile
from vpa.log.schema import STATE_TYPE, schema_text
from vpa.log.writer import status_record
from vpa.replay import ReplayConfig, replay


def _foreign_mcap(path: Path) -> Path:
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("x", "jsonschema", b"{}")
        channel = w.register_channel("/foo", "json", schema)
        w.add_message(channel, 1, b"{}", 1)
        w.finish()
    return path


def test_dataset_folder_replays_every_stream_in_name_order(tmp_dataset: Path, make_episode,
                                                           rrd_out: Path) -> None:
    a = make_episode(tmp_dataset, stream="labelled", steps=3, episode_id="a")
    b = make_episode(tmp_dataset, stream="observation", steps=4, episode_id="b")
    c = make_episode(tmp_dataset, stream="execution", steps=2, episode_id="c")
    result = replay(ReplayConfig(paths=(tmp_dataset, a), save=rrd_out))  # a twice: once
    assert [ep.episode_id for ep in result.episodes] == ["a", "b", "c"]
    rrd = read_rrd(rrd_out)
    for stream, eid, n, path in (("labelled", "a", 3, a), ("observation", "b", 4, b),
                                 ("execution", "c", 2, c)):
        assert rrd.rows(f"/episodes/{stream}/{eid}/observation/image") == n
        assert path.exists()
    tabs = set(rrd.containers)
    assert {"a", "b", "c", "overview"} <= tabs  # short names: the episode ids
    # Every view looks at data that is there.
    for view in rrd.views:
        assert any(e == view.origin or e.startswith(view.origin + "/") for e in rrd.entities), view


def test_episodes_option_picks_and_orders(tmp_dataset: Path, make_episode,
                                          rrd_out: Path) -> None:
    for eid in ("e1", "e2", "e3"):
        make_episode(tmp_dataset, stream="labelled", steps=2, episode_id=eid)
    result = replay(ReplayConfig(paths=(tmp_dataset,), save=rrd_out, episodes=("e3", "e1")))
    assert [ep.episode_id for ep in result.episodes] == ["e3", "e1"]
    assert {e.split("/")[3] for e in read_rrd(rrd_out).entities} == {"e1", "e3"}
    with pytest.raises(ReplayError, match=r"--episodes nope: not found in .*ids there are e1, e2"):
        replay(ReplayConfig(paths=(tmp_dataset,), save=rrd_out, episodes=("e1", "nope")))


def test_max_tabs_keeps_every_episode_in_the_recording(tmp_dataset: Path, make_episode,
                                                       rrd_out: Path) -> None:
    for i in range(3):
        make_episode(tmp_dataset, stream="observation", steps=2, episode_id=f"o{i}")
    seen: list[str] = []
    result = replay(ReplayConfig(paths=(tmp_dataset,), save=rrd_out, max_tabs=2),
                    on_warning=seen.append)
    # two tabs: the overview (the observations side by side) and the first episode's own
    assert result.tabs == 1 and len(result.episodes) == 3
    assert any("shows 1 of 3 episodes" in w for w in seen)
    rrd = read_rrd(rrd_out)
    assert all(rrd.rows(f"/episodes/observation/o{i}/observation/image") == 2 for i in range(3))
    assert rrd.containers.count("overview") == 1
    assert "o0" in rrd.containers and "o1" not in rrd.containers


@pytest.mark.parametrize(("make", "message"), [
    (lambda d: d / "missing", r"missing: no such file or directory"),
    (lambda d: d, r"nothing to replay: .*empty dataset folder"),
    (lambda d: _foreign_mcap(d / "foreign.mcap"), r"foreign.mcap: no vpa.episode metadata"),
    (lambda d: (d / "junk.mcap", (d / "junk.mcap").write_bytes(b"hello"))[0],
     r"junk.mcap: not an MCAP file"),
])
def test_bad_input_is_one_clear_error_and_no_file(tmp_dataset: Path, rrd_out: Path, make,
                                                  message: str) -> None:
    target = make(tmp_dataset)
    with pytest.raises(ReplayError, match=message):
        replay(ReplayConfig(paths=(target,), save=rrd_out))
    assert list(rrd_out.parent.iterdir()) == []  # no .rrd, no temporary left behind


def test_a_failed_replay_keeps_the_previous_file(tmp_dataset: Path, make_episode,
                                                 rrd_out: Path) -> None:
    good = make_episode(tmp_dataset, stream="observation", steps=2)
    replay(ReplayConfig(paths=(good,), save=rrd_out))
    before = rrd_out.read_bytes()
    foreign = _foreign_mcap(tmp_dataset.parent / "foreign.mcap")
    with pytest.raises(ReplayError, match="not a vpa episode"):
        replay(ReplayConfig(paths=(good, foreign), save=rrd_out))
    assert rrd_out.read_bytes() == before
    assert [p.name for p in rrd_out.parent.iterdir()] == [rrd_out.name]


def test_bad_files_in_a_folder_are_skipped_with_a_warning(tmp_dataset: Path, make_episode,
                                                         rrd_out: Path) -> None:
    make_episode(tmp_dataset, stream="observation", steps=2, episode_id="good")
    _foreign_mcap(tmp_dataset / "foreign.mcap")
    (tmp_dataset / "cut.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 20)
    make_episode(tmp_dataset, stream="labelled", steps=3, episode_id="crashed", finish=False)
    seen: list[str] = []
    result = replay(ReplayConfig(paths=(tmp_dataset,), save=rrd_out), on_warning=seen.append)
    assert [ep.episode_id for ep in result.episodes] == ["good"]
    assert any("skipped" in w and "foreign.mcap" in w and "not a vpa episode" in w
               for w in seen)
    assert any("skipped" in w and "cut.mcap" in w for w in seen)
    assert any("1 unfinished recording(s) crashed.mcap.partial" in w for w in seen)
    assert {e.split("/")[3] for e in read_rrd(rrd_out).entities} == {"good"}


def test_a_named_partial_is_a_partial_view(tmp_dataset: Path, make_episode,
                                           rrd_out: Path) -> None:
    partial = make_episode(tmp_dataset, stream="labelled", steps=5, episode_id="crashed",
                           flush_every=1, finish=False)
    assert partial.name == "crashed.mcap.partial"
    seen: list[str] = []
    result = replay(ReplayConfig(paths=(partial,), save=rrd_out), on_warning=seen.append)
    assert any("unfinished recording (.partial)" in w for w in seen)
    assert result.episodes[0].status == "incomplete"
    frames = read_rrd(rrd_out).rows("/episodes/labelled/crashed/observation/image")
    assert 0 < frames <= 5 and frames == result.episodes[0].frames
    # Picked by id from its folder, the same.
    again = replay(ReplayConfig(paths=(tmp_dataset,), save=rrd_out, episodes=("crashed",)))
    assert again.episodes[0].frames == frames


def test_the_same_episode_twice_is_replayed_once(tmp_path: Path, rrd_out: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    write_execution(tmp_path / "a", "same", steps=3)
    write_execution(tmp_path / "b", "same", steps=3)
    seen: list[str] = []
    result = replay(ReplayConfig(paths=(tmp_path / "a", tmp_path / "b"), save=rrd_out),
                    on_warning=seen.append)
    assert len(result.episodes) == 1
    assert any("already replayed" in w for w in seen)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({}, "nowhere to replay to: give --save OUT.rrd, --spawn, or both"),
    ({"save": Path("out.txt")}, "must end in .rrd"),
    ({"save": Path("/no/such/folder/x.rrd")}, "does not exist"),
    ({"save": Path("x.rrd"), "max_tabs": 0}, "max_tabs must be >= 1"),
])
def test_config_is_validated(kwargs: dict, message: str) -> None:
    with pytest.raises(ReplayError, match=message):
        ReplayConfig(paths=("x",), **kwargs)


def _corrupt_state_episode(folder: Path) -> Path:
    """A finished vpa episode whose one /state message is not CDR of vpa_msgs/msg/State."""
    facts = EpisodeFacts(episode_id="corrupt", stream="labelled", domain="x", source="sim",
                         state_names=("x_m",), image_shape=(16, 16, 3))
    f = McapFile(folder / "corrupt.mcap")
    f.metadata(META_EPISODE, facts.to_record())
    cid = f.channel("/state", STATE_TYPE, schema_text(STATE_TYPE))
    f.message(cid, b"\x00\x01\x00\x00\xff", 1, 0)
    f.metadata(META_STATUS, status_record("complete", 1, 1))
    return f.close()


def test_an_episode_that_does_not_decode(tmp_dataset: Path, make_episode,
                                         rrd_out: Path) -> None:
    bad = _corrupt_state_episode(tmp_dataset)
    make_episode(tmp_dataset, stream="observation", steps=2, episode_id="fine")
    with pytest.raises(ReplayError, match=r"corrupt.mcap: cannot decode a vpa_msgs/msg/State"):
        replay(ReplayConfig(paths=(bad,), save=rrd_out))
    seen: list[str] = []
    result = replay(ReplayConfig(paths=(tmp_dataset,), save=rrd_out), on_warning=seen.append)
    assert [ep.episode_id for ep in result.episodes] == ["fine"]
    assert any(w.startswith(f"skipped {bad}: cannot decode") for w in seen)
    assert {e.split("/")[3] for e in read_rrd(rrd_out).entities} == {"fine"}


def test_replay_points_into_an_evaluation_folder(tmp_path: Path, make_episode,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from vpa.cli import main

    run = tmp_path / "run"
    (run / "executions").mkdir(parents=True)
    make_episode(run / "executions", steps=2)
    assert main(["replay", str(run), "--save", str(tmp_path / "x.rrd")]) == 2
    err = capsys.readouterr().err
    assert err == (f"vpa replay: error: nothing to replay: {run}: an evaluation run folder; its "
                   f"episodes are in {run / 'executions'}: replay that (`vpa replay "
                   f"{run / 'executions'}`)\n")
    assert not (tmp_path / "x.rrd").exists()


def test_replay_save_onto_a_folder_is_refused(tmp_path: Path, make_episode,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    from vpa.cli import main

    ep = make_episode(tmp_path, steps=2)
    target = tmp_path / "out.rrd"
    target.mkdir()
    assert main(["replay", str(ep), "--save", str(target)]) == 2
    err = capsys.readouterr().err
    assert err == (f"vpa replay: error: --save {target}: is a folder; give a file name, e.g. "
                   f"{target / 'replay.rrd'}\n")
    assert list(target.iterdir()) == []
