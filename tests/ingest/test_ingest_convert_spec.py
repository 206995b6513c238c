"""The conversion spec: TOML → frozen dataclass, strict keys, canonical text."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

from vpa.constants import STREAM_LABELLED, STREAM_OBSERVATION
from vpa.errors import SpecError
from vpa.ingest.convert_spec import ConvertSpec

FULL = """
name = "rope-pr2"
domain = "rope"

[topics]
image = "/kinect/rgb"
action = "/poke"
action_fields = ["data"]
context = "/obstacles"

[sync]
max_age_s = 0.25
lookup = "this_frame"

[episodes]
reset_topic = "/reset"
gap_s = 2
max_frames = 100
min_frames = 3
stride = 2

[video]
fps = 30

[preprocess]
size = 64
steps = [
  {op = "crop", x = 80, y = 0, width = 480, height = 480},
  {op = "remove_background", color = [40, 160, 60], threshold = 20},
  {op = "grayscale"},
]
"""


def test_full_spec(tmp_path: Path) -> None:
    p = tmp_path / "rope.toml"
    p.write_text(FULL)
    spec = ConvertSpec.from_file(p)
    assert spec.name == "rope-pr2" and spec.domain == "rope"
    assert spec.topics.action_fields == ("data",) and spec.sync.lookup == "this_frame"
    assert spec.episodes.gap_s == 2.0 and isinstance(spec.episodes.gap_s, float)
    assert spec.video.fps == 30.0 and spec.episodes.stride == 2
    assert spec.stream == STREAM_LABELLED
    assert spec.preprocess(np.zeros((480, 640, 3), np.uint8)).shape == (64, 64, 1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.name = "x"  # type: ignore[misc]


def test_defaults_and_name_from_the_file(tmp_path: Path) -> None:
    p = tmp_path / "by-hand.toml"
    p.write_text("")
    spec = ConvertSpec.from_file(p)
    assert spec.name == "by-hand" and spec.stream == STREAM_OBSERVATION
    assert spec.sync.max_age_s == 0.5 and spec.episodes.min_frames == 2


def test_canonical_toml_round_trips_and_hashes_stably(tmp_path: Path) -> None:
    p = tmp_path / "rope.toml"
    p.write_text(FULL)
    spec = ConvertSpec.from_file(p)
    text = spec.to_toml()
    again = ConvertSpec.from_dict(tomllib.loads(text))
    assert again == spec and again.to_toml() == text and again.sha256 == spec.sha256
    p.write_text(FULL.replace("gap_s = 2", "gap_s   =   2.0  # the same"))
    assert ConvertSpec.from_file(p).sha256 == spec.sha256
    p.write_text(FULL.replace("gap_s = 2", "gap_s = 3"))
    assert ConvertSpec.from_file(p).sha256 != spec.sha256


@pytest.mark.parametrize(("text", "match"), [
    ('colour = "red"\n', r"unknown key\(s\) colour; allowed: name, domain, topics, sync, images, "
                         r"episodes, video, preprocess"),
    ('[topics]\nimag = "/x"\n', r"\[topics\]: unknown key\(s\) imag; allowed: image, action, "
                               r"action_fields, action_mode, state, state_fields, context"),
    ('[sync]\nmax_age_s = "1"\n', r"\[sync\]: max_age_s = '1' must be float"),
    ("[sync]\nmax_age_s = 0\n", r"max_age_s = 0.0 must be > 0"),
    ('[sync]\nlookup = "nearest"\n', r"lookup = 'nearest'; allowed: next_frame, this_frame"),
    ("[episodes]\nstride = 0\n", r"stride >= 1"),
    ("[episodes]\nmin_frames = true\n", r"min_frames = True must be int"),
    ('[topics]\naction_fields = "x"\n', r"action_fields = 'x' must be a list of strings"),
    ('[preprocess]\nsteps = [{op = "flip"}]\n', r"\[preprocess\]\.steps\[0\]: op = 'flip'"),
    ("topics = 3\n", r"\[topics\]: must be a table"),
    ("name = \n", r"not valid TOML"),
])
def test_bad_specs_name_the_file_the_key_and_the_allowed_values(tmp_path: Path, text: str,
                                                                match: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(SpecError, match=match) as info:
        ConvertSpec.from_file(p)
    assert str(p) in str(info.value)


def test_missing_spec_file(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="cannot read the spec"):
        ConvertSpec.from_file(tmp_path / "nope.toml")


def test_keys_added_later_are_written_only_when_set(tmp_path: Path) -> None:
    # specs that do not use them keep their canonical text, so their episodes keep their ids
    plain = ConvertSpec().to_toml()
    assert "action_mode" not in plain and "[images]" not in plain and "depth_max_m" not in plain
    p = tmp_path / "s.toml"
    p.write_text('[topics]\naction_mode = "delta"\n[images]\ndepth_max_m = 2.5\n')
    spec = ConvertSpec.from_file(p)
    text = spec.to_toml()
    assert 'action_mode = "delta"' in text and "[images]\ndepth_max_m = 2.5" in text
    again = tmp_path / "again.toml"
    again.write_text(text)
    assert ConvertSpec.from_file(again) == spec
    with pytest.raises(SpecError, match=r"action_mode = 'sideways'; allowed: auto, value, delta"):
        ConvertSpec.from_dict({"topics": {"action_mode": "sideways"}})
    with pytest.raises(SpecError, match=r"\[images\] depth_max_m = 0.0 must be > 0"):
        ConvertSpec.from_dict({"images": {"depth_max_m": 0}})
