"""Public bags written by other projects: each converts, or is refused in one clear line.

They are read from ``../shared/external/real-bags`` beside the repository (or the folder
``VPA_REAL_BAGS`` names); the tests skip when neither is there.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from support.datakit import files_of

from vpa.cli import main
from vpa.ingest.convert_spec import ConvertSpec, EpisodesSpec, TopicsSpec
from vpa.ingest.rosbag import convert_rosbag, list_topics
from vpa.log import EpisodeReader
from vpa.log.dataset import list_episodes

ROOT = Path(__file__).resolve().parents[2]


def _real_bags() -> Path | None:
    for folder in (os.environ.get("VPA_REAL_BAGS"), ROOT.parent / "shared" / "external" /
                   "real-bags"):
        if folder and Path(folder).is_dir():
            return Path(folder)
    return None


BAGS = _real_bags()
pytestmark = pytest.mark.skipif(BAGS is None, reason="no ../shared/external/real-bags "
                                "(set VPA_REAL_BAGS)")


def _bag(name: str) -> Path:
    assert BAGS is not None
    path = BAGS / name
    if not path.exists():
        pytest.skip(f"{name} is not in {BAGS}")
    return path


def _convert(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(["convert", "rosbag", *args])
    got = capsys.readouterr()
    assert "Traceback" not in got.err
    return code, got.out, got.err


def test_dashing_sqlite_with_old_type_names(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    bag = _bag("rosbag2js-sample.db3")
    roles = {t.topic: t for t in list_topics(bag)}
    assert roles["/image"].msgtype == "sensor_msgs/Image" and roles["/image"].role == "image"
    assert roles["/image"].detail == "640x480 bgr8"
    assert roles["/image/compressed"].role == "image"
    assert roles["/image/compressed"].detail.startswith("640x480 ")
    for topic in ("/image", "/image/compressed"):
        code, _, err = _convert(capsys, str(bag), "--image-topic", topic, "--out",
                                str(tmp_path / "out"))
        assert code == 2 and err.count("\n") == 1
        assert "its one episode has 1 frame(s), fewer than the minimum of 2" in err
        # with a minimum of one frame it converts: a 640x480 picture, preprocessed
        report = convert_rosbag([bag], ConvertSpec(topics=TopicsSpec(image=topic),
                                                   episodes=EpisodesSpec(min_frames=1)),
                                tmp_path / topic.replace("/", "_"))
        (path,) = list_episodes(tmp_path / topic.replace("/", "_"))
        _, frames = EpisodeReader(path).frames()
        assert report.written == 1 and frames.shape == (1, 64, 64, 3)
        assert frames.std() > 10  # a picture, not a blank
    code, out, _ = _convert(capsys, str(bag), "--list-topics")
    assert code == 0 and "/image  sensor_msgs/Image  1  image (640x480 bgr8)" in out


@pytest.mark.parametrize("name", ["rosbag2-talker-sqlite3", "rosbag2-talker-mcap"])
def test_talker_bags_have_no_image_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         name: str) -> None:
    code, _, err = _convert(capsys, str(_bag(name)), "--out", str(tmp_path / "out"))
    assert code == 2 and err.count("\n") == 1
    assert "no image topic" in err and "/topic (std_msgs/msg/String)" in err
    assert "/rosout (rcl_interfaces/msg/Log)" in err
    assert files_of(tmp_path / "out") == []


def test_custom_types_list_and_refuse(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                      ) -> None:
    bag = _bag("rosbag2-cdr-test-mcap")
    code, out, _ = _convert(capsys, str(bag), "--list-topics")
    assert code == 0 and "/array_topic  test_msgs/msg/Arrays  4  numbers" in out
    assert main(["info", str(bag)]) in (0, 1, 2)  # a report, never a traceback
    assert "Traceback" not in capsys.readouterr().err
    code, _, err = _convert(capsys, str(bag), "--out", str(tmp_path / "out"))
    assert code == 2 and err.count("\n") == 1 and "no image topic" in err


def test_turtlesim_shows_its_action_topics(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                           ) -> None:
    bag = _bag("rosbagjs-turtlesim.bag")
    code, out, _ = _convert(capsys, str(bag), "--list-topics")
    assert code == 0
    for turtle in ("turtle1", "turtle2"):
        assert f"/{turtle}/cmd_vel  geometry_msgs/msg/Twist  " in out
        line = next(x for x in out.splitlines() if f"/{turtle}/cmd_vel " in x)
        assert line.endswith("  action (fields linear.x, linear.y, linear.z, angular.x, "
                             "angular.y, angular.z)")
    code, _, err = _convert(capsys, str(bag), "--action-topic", "/turtle1/cmd_vel", "--out",
                            str(tmp_path / "out"))
    assert code == 2 and err.count("\n") == 1 and "no image topic" in err


def test_placeholder_image_names_topic_size_and_bytes(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    bag = _bag("rosbags-rs-test-bag-mcap")
    code, out, _ = _convert(capsys, str(bag), "--list-topics")
    assert code == 0 and "/test/sensor_msgs/image  sensor_msgs/msg/Image  2  image " \
        "(does not decode: rgb8 image 640x480 (step 1920) has 30 data bytes" in out
    code, _, err = _convert(capsys, str(bag), "--image-topic", "/test/sensor_msgs/image",
                            "--out", str(tmp_path / "out"))
    assert code == 2 and err.count("\n") == 1
    assert "/test/sensor_msgs/image at " in err
    assert "rgb8 image 640x480 (step 1920) has 30 data bytes; expected 921600" in err
    code, _, err = _convert(capsys, str(bag), "--out", str(tmp_path / "out"))
    assert code == 2 and "2 image topics (/test/sensor_msgs/compressed_image, " \
        "/test/sensor_msgs/image); pick one with --image-topic" in err
    assert files_of(tmp_path / "out") == []


@pytest.mark.parametrize("name", ["sample-diagnostics.mcap", "truncated.mcap"])
def test_diagnostics_mcap_and_its_truncated_copy(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str],
                                                 name: str) -> None:
    bag = _bag(name)
    code, _, err = _convert(capsys, str(bag), "--out", str(tmp_path / "out"))
    assert code == 2 and err.count("\n") == 1
    if name == "truncated.mcap":
        assert "truncated or corrupt" in err
    else:
        assert "no image topic" in err and "/diagnostics_agg" in err
    assert files_of(tmp_path / "out") == []


def test_the_whole_folder_never_raises_a_traceback(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert BAGS is not None
    for bag in sorted(BAGS.iterdir()):
        if bag.suffix == ".md":
            continue
        for args in (["--list-topics"], ["--out", str(tmp_path / "out")]):
            code, _, err = _convert(capsys, str(bag), *args)
            assert code in (0, 2), (bag, args)
            assert code == 0 or err.count("\n") == 1, (bag, err)
