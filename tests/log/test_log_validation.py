"""Every reader refuses an episode whose metadata disagrees with itself or with the file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support.corrupt_kit import flip_attachment_byte, rewrite

from vpa.cli import main
from vpa.errors import LogReadError, LogWriteError
from vpa.log import EpisodeFacts, EpisodeReader
from vpa.log.inspect import inspect_file

EID = "labelled-two-block-s0-n4"

# (name, rewrite arguments, the message the reader must give)
CASES = [
    ("shape-zero", {"episode": {"image_shape": "[0, 16, 3]"}}, r"image_shape \[0, 16, 3\]"),
    ("shape-two", {"episode": {"image_shape": "[16, 16]"}}, r"image_shape \[16, 16\]"),
    ("shape-huge", {"episode": {"image_shape": "[100000, 16, 3]"}}, r"image_shape \[100000"),
    ("shape-float", {"episode": {"image_shape": "[16.5, 16, 3]"}}, r"image_shape"),
    ("shape-bool", {"episode": {"image_shape": "[true, 16, 3]"}}, r"image_shape"),
    ("shape-channels", {"episode": {"image_shape": "[16, 16, 7]"}}, r"C one of \(1, 3\)"),
    ("shape-text", {"episode": {"image_shape": '"abc"'}}, r"image_shape = '\"abc\"'"),
    ("shape-json", {"episode": {"image_shape": "[16, 16"}}, r"image_shape = .* does not parse"),
    ("env-list", {"episode": {"env_params": "[1, 2]"}}, r"env_params is list \[1, 2\], not an"),
    ("extra-number", {"episode": {"extra": "5"}}, r"extra is int 5, not an object"),
    ("names-text", {"episode": {"action_names": '"dx"'}}, r"action_names = .* does not parse"),
    ("names-numbers", {"episode": {"action_names": "[1, 2]"}}, r"action_names \(1, 2\) is not"),
    ("names-repeat", {"episode": {"state_names": '["a", "a", "b"]'}}, r"repeats a name"),
    ("seed-text", {"episode": {"seed": "seven"}}, r"seed = 'seven' does not parse"),
    ("status-missing", {"status": None}, r"no vpa.status record"),
    ("status-unknown", {"status": {"status": "great"}}, r"status 'great' is not one of"),
    ("status-nostatus", {"status": {"status": None}}, r"status None is not one of"),
    ("status-steps", {"status": {"steps": "9"}}, r"vpa.status steps = 9, the file holds 4"),
    ("status-steps-text", {"status": {"steps": "four"}}, r"steps = 'four' is not a count"),
    ("status-messages", {"status": {"messages": "3"}}, r"vpa.status messages = 3, the file"),
    ("id-differs", {"episode": {"episode_id": "someone-else"}},
     r"episode_id 'someone-else' differs from the file name"),
    ("step-beyond", {"step_of": lambda s: s + 4_000_000_000,
                     "status": {"steps": "4000000004"}},
     r"step 4000000003 is beyond the largest step an index stores \(2147483647\)"),
    ("spec-sha", {"episode": {"spec_sha256": "0" * 64}},
     r"attachment recorder_spec.toml has sha256 .*, spec_sha256 says 000000000000"),
]


@pytest.fixture
def good(tmp_path: Path, make_episode) -> Path:
    folder = tmp_path / "src"
    folder.mkdir()
    return make_episode(folder, steps=4)


def _bad(good: Path, folder: Path, kwargs: dict) -> Path:
    folder.mkdir(exist_ok=True)
    return rewrite(good, folder / good.name, **kwargs)


def test_the_kit_copies_a_good_episode_faithfully(good: Path, tmp_path: Path) -> None:
    copy = _bad(good, tmp_path / "copy", {})
    a, b = EpisodeReader(good), EpisodeReader(copy)
    assert (a.facts, a.status, a.topics) == (b.facts, b.status, b.topics)
    assert (a.actions()[1] == b.actions()[1]).all()


@pytest.mark.parametrize(("name", "kwargs", "match"), CASES, ids=[c[0] for c in CASES])
def test_reader_refuses(good: Path, tmp_path: Path, name: str, kwargs: dict,
                        match: str) -> None:
    bad = _bad(good, tmp_path / name, kwargs)
    with pytest.raises(LogReadError, match=match) as info:
        EpisodeReader(bad)
    assert str(info.value).startswith(f"{bad}: ") and "\n" not in str(info.value)


def test_attachment_crc_is_checked(good: Path, tmp_path: Path) -> None:
    bad = _bad(good, tmp_path / "crc", {})
    flip_attachment_byte(bad, b'name = "synthetic"')
    with pytest.raises(LogReadError, match=r"attachment 'recorder_spec.toml' fails its CRC"):
        EpisodeReader(bad)
    with pytest.raises(LogReadError, match=r"fails its CRC .*restore it from a copy"):
        inspect_file(bad)


def test_action_width_must_match_its_names(good: Path, tmp_path: Path) -> None:
    bad = _bad(good, tmp_path / "width", {"episode": {"action_names": '["dx_m"]'}})
    ep = EpisodeReader(bad)  # the width shows when actions are read
    with pytest.raises(LogReadError, match=r"/action step 0 has 2 values, action_names names 1 "
                                           r"\(\['dx_m'\]\)"):
        ep.actions()


def test_partials_may_lack_a_status(tmp_dataset: Path, make_episode) -> None:
    partial = make_episode(tmp_dataset, steps=3, finish=False)
    ep = EpisodeReader(partial, allow_partial=True)
    assert ep.status == "incomplete" and ep.steps == 3


def test_facts_refuse_bad_values_when_written() -> None:
    with pytest.raises(LogWriteError, match=r"image_shape \[64, 0, 3\].*env_params is str"):
        EpisodeFacts(episode_id="e", stream="labelled", domain="d", source="s",
                     image_shape=(64, 0, 3), env_params="x")  # type: ignore[arg-type]


def test_info_on_a_fifo_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fifo = tmp_path / "pipe.mcap"
    import os

    os.mkfifo(fifo)
    assert main(["info", str(fifo)]) == 2
    err = capsys.readouterr().err
    assert "not a regular file (a FIFO" in err and len(err.strip().splitlines()) == 1


def test_info_names_the_problem(good: Path, tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    bad = _bad(good, tmp_path / "info", {"status": {"steps": "9"}})
    assert main(["info", str(bad), "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert "vpa.status steps = 9" in out["episode_error"]


def test_summary_crc_is_checked(good: Path, tmp_path: Path) -> None:
    from vpa.log.scan import scan

    bad = _bad(good, tmp_path / "summary", {})
    data = bytearray(bad.read_bytes())
    summary_start = int.from_bytes(data[-8 - 20 : -8 - 12], "little")
    data[summary_start + 12] ^= 0x01  # inside the summary's first record
    bad.write_bytes(bytes(data))
    with pytest.raises(LogReadError, match=r"the summary section fails its CRC"):
        EpisodeReader(bad)
    assert scan(good).complete  # the good file's summary CRC holds


def test_non_finite_actions_are_refused(tmp_path: Path) -> None:
    import struct

    from mcap.writer import Writer

    from vpa.constants import META_EPISODE, META_STATUS, TOPIC_ACTION
    from vpa.log.schema import ACTION_TYPE, encode_vector_msg, schema_text
    from vpa.log.writer import status_record

    path = tmp_path / "nan.mcap"
    facts = EpisodeFacts(episode_id="nan", stream="labelled", domain="d", source="s",
                         action_names=("dx",), image_shape=(4, 4, 3))
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        w.add_metadata(META_EPISODE, facts.to_record())
        sid = w.register_schema(ACTION_TYPE, "ros2msg", schema_text(ACTION_TYPE))
        cid = w.register_channel(TOPIC_ACTION, "cdr", sid)
        data = bytearray(encode_vector_msg(0, np.array([1.0])))
        data[-8:] = struct.pack("<d", float("nan"))
        w.add_message(cid, 1, bytes(data), 1, 0)
        w.add_metadata(META_STATUS, status_record("complete", 1, 1))
        w.finish()
    with pytest.raises(LogReadError, match=r"/action step 0 holds non-finite values \[nan\]"):
        EpisodeReader(path).actions()
