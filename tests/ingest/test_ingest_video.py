"""Converting a real video (MJPG .avi written with cv2.VideoWriter) into observation episodes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support.datakit import files_of, write_video

from vpa.cli import main
from vpa.constants import STREAM_OBSERVATION
from vpa.errors import ConvertError
from vpa.ingest.convert_spec import ConvertSpec, EpisodesSpec, VideoSpec
from vpa.ingest.video import convert_video, parse_source
from vpa.log import EpisodeReader
from vpa.log.dataset import list_episodes


def test_video_to_episodes_by_frame_count(tmp_path: Path) -> None:
    frames = write_video(tmp_path / "hand.avi", 10, fps=10.0)
    spec = ConvertSpec(domain="rope", episodes=EpisodesSpec(max_frames=4))
    report = convert_video(tmp_path / "hand.avi", spec, tmp_path / "out")
    assert [e.frames for e in report.episodes] == [4, 4, 2] and report.messages == 10
    eps = sorted((EpisodeReader(p) for p in list_episodes(tmp_path / "out")),
                 key=lambda e: e.facts.extra["episode_index"])
    assert all(e.facts.stream == STREAM_OBSERVATION and e.facts.domain == "rope" for e in eps)
    assert eps[0].facts.source == "video:hand.avi"
    # times: the file's timestamps (10 fps)
    assert [m.log_time_ns for m in eps[1].messages("/observation/image")] == [
        400_000_000, 500_000_000, 600_000_000, 700_000_000]
    _, got = eps[0].frames()
    want = spec.preprocess(frames[1]).astype(int)
    assert got.shape == (4, 64, 64, 3) and np.abs(got[1].astype(int) - want).mean() < 4


def test_converting_a_video_twice_skips_it(tmp_path: Path) -> None:
    write_video(tmp_path / "v.avi", 6)
    spec = ConvertSpec(episodes=EpisodesSpec(max_frames=3))
    a = convert_video(tmp_path / "v.avi", spec, tmp_path / "out")
    b = convert_video(tmp_path / "v.avi", spec, tmp_path / "out")
    assert a.written == 2 and b.written == 0 and b.existing == 2
    assert [e.episode_id for e in a.episodes] == [e.episode_id for e in b.episodes]
    assert len(files_of(tmp_path / "out")) == 2


def test_gap_fps_stride_and_total(tmp_path: Path) -> None:
    write_video(tmp_path / "v.avi", 12)
    # fps override = 1 frame/s, stride 2 → kept frames 2 s apart; a gap of 1.5 s cuts each
    spec = ConvertSpec(episodes=EpisodesSpec(gap_s=1.5, stride=2, min_frames=1),
                       video=VideoSpec(fps=1.0, max_frames=8))
    report = convert_video(tmp_path / "v.avi", spec, tmp_path / "out")
    assert report.messages == 8 and [e.frames for e in report.episodes] == [1, 1, 1, 1]


def test_bad_video_sources(tmp_path: Path) -> None:
    with pytest.raises(ConvertError, match="no such video file"):
        convert_video(tmp_path / "missing.avi", ConvertSpec(), tmp_path / "out")
    (tmp_path / "junk.avi").write_bytes(b"junk" * 100)
    with pytest.raises(ConvertError, match="cannot open the video file"):
        convert_video(tmp_path / "junk.avi", ConvertSpec(), tmp_path / "out")
    assert files_of(tmp_path / "out") == []
    assert parse_source("0") == 0 and parse_source("a.mp4") == "a.mp4"


def test_cli_convert_video(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_video(tmp_path / "v.avi", 5)
    spec = tmp_path / "video.toml"
    spec.write_text('domain = "rope"\n[preprocess]\nsteps = [{op = "grayscale"}]\n')
    code = main(["convert", "video", str(tmp_path / "v.avi"), "--spec", str(spec), "--out",
                 str(tmp_path / "out"), "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["written"] == 1 and report["frames"] == 5
    ep = EpisodeReader(list_episodes(tmp_path / "out")[0])
    assert ep.facts.image_shape == (64, 64, 1) and ep.facts.spec_name == "video"
