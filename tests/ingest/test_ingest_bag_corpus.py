"""A corpus of bags written with rosbags (ROS 1, ROS 2 sqlite3 and mcap, Dashing-era sqlite3)
and with mcap (Foxglove protobuf and JSON), every image encoding and action type, each
converted and checked frame by frame against what was published."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support.datakit import (
    ACTION_TOPIC,
    ACTION_TYPES,
    ALL_ENCODINGS,
    FOXGLOVE_ENCODINGS,
    IMAGE_TOPIC,
    PERIOD_NS,
    RESET_TOPIC,
    T0_NS,
    _AnyWriter,
    files_of,
    make_bag,
    make_foxglove_mcap,
    scene,
)

from vpa.cli import main
from vpa.constants import STREAM_LABELLED
from vpa.errors import ConvertError
from vpa.ingest.convert_spec import ConvertSpec, EpisodesSpec, SyncSpec, TopicsSpec
from vpa.ingest.rosbag import convert_rosbag, list_topics
from vpa.log import EpisodeReader
from vpa.log.dataset import list_episodes

SIDE = 64  # the converted size: frames are not resized, so they are the published pixels
BAG_KINDS = ("ros1", "sqlite3", "mcap", "dashing-db3")


def _episodes(out: Path) -> list[EpisodeReader]:
    eps = [EpisodeReader(p) for p in list_episodes(out)]
    return sorted(eps, key=lambda e: e.messages("/observation/image")[0].log_time_ns)


def _frames_match(ep: EpisodeReader, want: list[np.ndarray]) -> None:
    steps, frames = ep.frames()
    assert steps.tolist() == list(range(len(want)))
    for i, (got, exp) in enumerate(zip(frames, want, strict=True)):
        exp = exp[:, :, :3] if exp.shape[2] == 4 else exp
        assert got.shape == exp.shape, i
        np.testing.assert_array_equal(got, exp, err_msg=f"frame {i}")


@pytest.mark.parametrize("storage", BAG_KINDS)
@pytest.mark.parametrize("encoding", ALL_ENCODINGS)
def test_every_image_encoding_in_every_bag_kind_frame_by_frame(tmp_path: Path, storage: str,
                                                               encoding: str) -> None:
    bag = make_bag(tmp_path / "bag", storage=storage, encoding=encoding, frames=3, width=SIDE,
                   height=SIDE)
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC))
    report = convert_rosbag([bag.path], spec, tmp_path / "out")
    assert report.written == 1 and report.frames == 3
    (ep,) = _episodes(tmp_path / "out")
    _frames_match(ep, bag.frames)
    assert [m.log_time_ns for m in ep.messages("/observation/image")] == bag.times_ns
    if encoding in ("16UC1", "32FC1") or encoding.startswith("compressed-depth"):
        # near is dark, far is bright, unknown is 0: the corner hole and the 1 m box
        _, frames = ep.frames()
        assert frames[0][0, 0, 0] == 0 and abs(int(frames[0][25, 10, 0]) - 64) <= 1


@pytest.mark.parametrize("message_encoding", ["protobuf", "json"])
@pytest.mark.parametrize("encoding", FOXGLOVE_ENCODINGS)
def test_foxglove_images_in_mcap_frame_by_frame(tmp_path: Path, message_encoding: str,
                                                encoding: str) -> None:
    pytest.importorskip("google.protobuf")  # the writer builds Foxglove's schemas with it
    bag = make_foxglove_mcap(tmp_path / "fox", message_encoding=message_encoding,
                             encoding=encoding, frames=3, width=SIDE, height=SIDE)
    (listing,) = list_topics(bag.path)
    assert listing.role == "image" and listing.detail.startswith(f"{SIDE}x{SIDE}")
    report = convert_rosbag([bag.path], ConvertSpec(), tmp_path / "out")  # the one image topic
    assert report.written == 1
    (ep,) = _episodes(tmp_path / "out")
    _frames_match(ep, bag.frames)
    assert [m.log_time_ns for m in ep.messages("/observation/image")] == bag.times_ns


def test_foxglove_images_with_ros2_actions_in_one_file(tmp_path: Path) -> None:
    pytest.importorskip("google.protobuf")
    bag = make_foxglove_mcap(tmp_path / "fox", encoding="rgb8", frames=4, width=SIDE,
                             height=SIDE, actions=True)
    roles = {t.topic: t.role for t in list_topics(bag.path)}
    assert roles == {IMAGE_TOPIC: "image", ACTION_TOPIC: "action"}
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC, action=ACTION_TOPIC))
    convert_rosbag([bag.path], spec, tmp_path / "out")
    (ep,) = _episodes(tmp_path / "out")
    _frames_match(ep, bag.frames)
    assert ep.facts.action_names == _NAMES["twist"]
    np.testing.assert_allclose(ep.actions()[1], np.stack(bag.actions))
    assert [m.log_time_ns for m in ep.messages("/action")] == bag.action_times_ns


def test_a_foxglove_file_with_a_bad_message_is_one_error(tmp_path: Path) -> None:
    pytest.importorskip("google.protobuf")
    bag = make_foxglove_mcap(tmp_path / "fox", message_encoding="json", encoding="rgb8",
                             compressed_chunks=False)
    data = bag.path.read_bytes()
    # the second message's JSON cut open (same length, so the file stays well-formed)
    i = data.index(b'{"timestamp"', data.index(b'{"timestamp"') + 1)
    bag.path.write_bytes(data[:i] + b"!" + data[i + 1:])
    with pytest.raises(ConvertError, match=r"foxglove.RawImage message on /camera/image at "
                       r"\d+ ns does not deserialise"):
        convert_rosbag([bag.path], ConvertSpec(), tmp_path / "out")
    assert files_of(tmp_path / "out") == []


# --- actions -------------------------------------------------------------------------------------

_NAMES = {
    "float32": ("data[0]", "data[1]"),
    "float64": ("data[0]", "data[1]"),
    "twist": tuple(f"{a}.{c}" for a in ("linear", "angular") for c in "xyz"),
    "twist_stamped": tuple(f"twist.{a}.{c}" for a in ("linear", "angular") for c in "xyz"),
    "joint_state": ("position.shoulder", "position.elbow", "velocity.shoulder", "velocity.elbow"),
    "point": ("x", "y", "z"),
    "pose_stamped": tuple(f"delta.pose.{p}.{c}" for p, cs in (("position", "xyz"),
                                                               ("orientation", "xyzw"))
                          for c in cs),
}


@pytest.mark.parametrize("storage", BAG_KINDS)
@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_every_action_type_in_every_bag_kind_value_by_value(tmp_path: Path, storage: str,
                                                            action_type: str) -> None:
    pose = action_type == "pose_stamped"
    # a command follows its frame by 30 ms; a pose is sampled 10 ms before its frame
    bag = make_bag(tmp_path / "bag", storage=storage, frames=5, actions=True,
                   action_type=action_type, action_lag_ns=-10_000_000 if pose else 30_000_000,
                   width=SIDE, height=SIDE)
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC, action=ACTION_TOPIC))
    report = convert_rosbag([bag.path], spec, tmp_path / "out")
    (ep,) = _episodes(tmp_path / "out")
    assert ep.facts.stream == STREAM_LABELLED
    assert ep.facts.action_names == _NAMES[action_type]
    steps, actions = ep.actions()
    assert steps.tolist() == [0, 1, 2, 3]
    if pose:  # the change from frame t to t+1: 0.1 m along x, -0.2 m along y, 0.1 rad about z
        turn = np.array([0.0, 0.0, np.sin(0.05), np.cos(0.05)])
        want = np.tile(np.concatenate([[0.1, -0.2, 0.0], turn]), (4, 1))
        times = bag.action_times_ns[1:]
    else:
        want = np.stack(bag.actions)
        times = bag.action_times_ns
    np.testing.assert_allclose(actions, want, rtol=1e-6, atol=1e-9)
    assert [m.log_time_ns for m in ep.messages("/action")] == times
    sync = ep.facts.extra["sync"]
    assert sync["matched"] == 4 and sync["dropped"] == 0 and sync["frames"] == 5
    assert sync["max_skew_ns"] == (10_000_000 if pose else PERIOD_NS - 30_000_000)
    assert report.episodes[0].sync == sync
    _frames_match(ep, bag.frames)


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_joint_states_in_shuffled_order_and_from_two_publishers(
        tmp_path: Path, storage: str, capsys: pytest.CaptureFixture[str]) -> None:
    """An arm driver that lists its joints in a different order each time, and a gripper that
    publishes its own JointState on the same topic: values follow the joint names, and the
    gripper's messages are left out once the arm's joints are selected."""
    from support.datakit import T0_NS, _header, expected_image, image_msg

    bag_path = tmp_path / ("bag.bag" if storage == "ros1" else "bag")
    w = _AnyWriter(bag_path, storage)
    JointState = w.store.types["sensor_msgs/msg/JointState"]
    want = []
    for i in range(4):
        t = T0_NS + i * PERIOD_NS
        src, _ = expected_image(i, "rgb8", SIDE, SIDE)
        msgtype, msg = image_msg(w.store, w.ros1, src, "rgb8", t, i)
        w.write(IMAGE_TOPIC, msgtype, msg, t)
        if i == 3:
            break
        arm = {"shoulder": 0.1 * i, "elbow": -0.2 * i}
        order = ["shoulder", "elbow"] if i % 2 == 0 else ["elbow", "shoulder"]
        w.write("/joint_states", "sensor_msgs/msg/JointState", JointState(
            header=_header(w.store, w.ros1, t + 10_000_000, i), name=order,
            position=np.array([arm[n] for n in order]), velocity=np.zeros(0),
            effort=np.zeros(0)), t + 10_000_000)
        w.write("/joint_states", "sensor_msgs/msg/JointState", JointState(
            header=_header(w.store, w.ros1, t + 20_000_000, i), name=["gripper"],
            position=np.array([0.04]), velocity=np.zeros(0), effort=np.zeros(0)),
            t + 20_000_000)
        want.append([arm["shoulder"], arm["elbow"]])
    w.close()
    listing = {t.topic: t for t in list_topics(bag_path)}
    assert listing["/joint_states"].role == "action"
    assert listing["/joint_states"].detail == "fields position.shoulder, position.elbow"
    args = ["convert", "rosbag", str(bag_path), "--image-topic", IMAGE_TOPIC,
            "--action-topic", "/joint_states"]
    out = tmp_path / "out"
    assert main([*args, "--out", str(out)]) == 2  # the gripper's message differs: one line
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pick the joints to keep with [topics] action_fields" in err
    assert main([*args, "--action-fields", "position.shoulder,position.elbow",
                 "--out", str(out)]) == 0
    (ep,) = _episodes(out)
    assert ep.facts.action_names == ("position.shoulder", "position.elbow")
    np.testing.assert_allclose(ep.actions()[1], want)
    assert ep.facts.extra["sync"]["actions_received"] == 3  # the arm's messages only
    capsys.readouterr()
    assert main([*args, "--action-fields", "position.wrist", "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "none of its 6 JointState message(s) has every field of ['position.wrist']" in err
    # the same selection rule for a state topic (from a spec: --state-topic has no fields flag)
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC, state="/joint_states",
                                         state_fields=("position.elbow",)))
    convert_rosbag([bag_path], spec, tmp_path / "o3")
    (ep,) = _episodes(tmp_path / "o3")
    assert ep.facts.state_names == ("position.elbow",)
    bad = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC, state="/joint_states",
                                        state_fields=("position.wrist",)))
    with pytest.raises(ConvertError, match=r"would have no state: /joint_states: none of its"):
        convert_rosbag([bag_path], bad, tmp_path / "o4")


@pytest.mark.parametrize(("action_type", "fields", "names", "columns"), [
    ("joint_state", "position", ("position.shoulder", "position.elbow"), [0, 1]),
    ("joint_state", "velocity", ("velocity.shoulder", "velocity.elbow"), [2, 3]),
    ("joint_state", "velocity.elbow,position.shoulder", ("velocity.elbow", "position.shoulder"),
     [3, 0]),
    ("twist_stamped", "twist.linear.x,twist.angular.z", ("twist.linear.x", "twist.angular.z"),
     [0, 5]),
])
def test_action_fields_pick_what_is_kept(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         action_type: str, fields: str,
                                         names: tuple[str, ...], columns: list[int]) -> None:
    bag = make_bag(tmp_path / "bag", storage="ros1", frames=4, actions=True,
                   action_type=action_type, action_lag_ns=30_000_000)
    out = tmp_path / "out"
    assert main(["convert", "rosbag", str(bag.path), "--image-topic", IMAGE_TOPIC,
                 "--action-topic", ACTION_TOPIC, "--action-fields", fields, "--out",
                 str(out)]) == 0
    (ep,) = _episodes(out)
    assert ep.facts.action_names == names
    np.testing.assert_allclose(ep.actions()[1], np.stack(bag.actions)[:, columns])
    assert "3 action(s) matched to 4 frames" in capsys.readouterr().out


def test_action_mode_value_keeps_poses_as_they_are(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "bag", frames=4, actions=True, action_type="pose_stamped",
                   action_lag_ns=30_000_000)
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC, action=ACTION_TOPIC,
                                         action_mode="value"))
    convert_rosbag([bag.path], spec, tmp_path / "out")
    (ep,) = _episodes(tmp_path / "out")
    assert ep.facts.action_names[0] == "pose.position.x"
    np.testing.assert_allclose(ep.actions()[1], np.stack(bag.actions[:3]))


def test_delta_mode_on_a_command_topic_differences_it(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "bag", frames=5, actions=True, action_type="point",
                   action_lag_ns=-10_000_000)
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC, action=ACTION_TOPIC,
                                         action_mode="delta"), sync=SyncSpec(max_age_s=0.05))
    convert_rosbag([bag.path], spec, tmp_path / "out")
    (ep,) = _episodes(tmp_path / "out")
    steps, actions = ep.actions()
    # points 0..3 at frames 0..3, none fresh at frame 4: deltas 0->1, 1->2, 2->3
    assert steps.tolist() == [0, 1, 2] and ep.facts.action_names == ("delta.x", "delta.y",
                                                                     "delta.z")
    np.testing.assert_allclose(actions, np.tile([0.1, -0.2, 0.0], (3, 1)), atol=1e-12)
    assert ep.facts.extra["sync"]["dropped"] == 1


# --- episodes, several bags ---------------------------------------------------------------------

def test_episode_boundaries_whole_bag_gap_and_marker(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", frames=9, resets_before=[3], gap_before=[6], width=SIDE,
                   height=SIDE)
    for episodes, lengths in ((EpisodesSpec(), [9]), (EpisodesSpec(gap_s=1.0), [6, 3]),
                              (EpisodesSpec(reset_topic=RESET_TOPIC), [3, 6]),
                              (EpisodesSpec(reset_topic=RESET_TOPIC, gap_s=1.0), [3, 3, 3])):
        out = tmp_path / f"out{len(lengths)}{episodes.gap_s}"
        spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC), episodes=episodes)
        report = convert_rosbag([bag.path], spec, out)
        assert [e.frames for e in report.episodes] == lengths
        eps = _episodes(out)
        starts = np.cumsum([0, *lengths[:-1]])
        for ep, s, n in zip(eps, starts, lengths, strict=True):
            _frames_match(ep, bag.frames[s : s + n])


def test_a_folder_of_bags_and_a_list_of_bags(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                             ) -> None:
    folder = tmp_path / "run"
    folder.mkdir()
    a = make_bag(folder / "a", storage="ros1", frames=3, width=SIDE, height=SIDE)
    b = make_bag(folder / "b", storage="mcap", frames=4, width=SIDE, height=SIDE)
    c = make_bag(tmp_path / "c", storage="dashing-db3", frames=2, width=SIDE, height=SIDE)
    (folder / "notes.txt").write_text("not a bag")
    out = tmp_path / "out"
    assert main(["convert", "rosbag", str(folder), str(c.path), "--image-topic", IMAGE_TOPIC,
                 "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["sources"] == [str(a.path), str(b.path), str(c.path)]
    assert report["written"] == 3 and report["frames"] == 9
    by_bag = {Path(e.facts.extra["bag"]).name: e for e in _episodes(out)}
    _frames_match(by_bag["a.bag"], a.frames)
    _frames_match(by_bag["b"], b.frames)
    _frames_match(by_bag["c.db3"], c.frames)
    assert main(["convert", "rosbag", str(folder), "--list-topics"]) == 0
    listing = capsys.readouterr().out
    assert f"{a.path}\n" in listing and f"{b.path}\n" in listing


def test_too_short_episodes_are_reported_with_the_minimum(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    bag = make_bag(tmp_path / "a", frames=5, resets_before=[1, 2])  # episodes of 1, 1, 3
    out = tmp_path / "out"
    assert main(["convert", "rosbag", str(bag.path), "--reset-topic", RESET_TOPIC,
                 "--min-frames", "3", "--out", str(out)]) == 0
    assert "1 episode(s) written, 0 already there, 2 too short (fewer than 3 frames)" in \
        capsys.readouterr().out
    one = make_bag(tmp_path / "one", frames=1)
    assert main(["convert", "rosbag", str(one.path), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nothing converted: its one episode has 1 frame(s), " \
        "fewer than the minimum of 2 for an episode ([episodes] min_frames, --min-frames)" in err
    assert files_of(tmp_path / "o2") == []


# --- type names and unsupported encodings --------------------------------------------------------

def test_old_type_spellings_are_accepted_and_never_named_as_refused(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "old", storage="dashing-db3", frames=2, extra_topics=True,
                   actions=True, action_type="twist")
    roles = {t.topic: (t.msgtype, t.role) for t in list_topics(bag.path)}
    assert roles[IMAGE_TOPIC] == ("sensor_msgs/Image", "image")
    assert roles[ACTION_TOPIC] == ("geometry_msgs/Twist", "action")
    assert roles["/chatter"] == ("std_msgs/String", "")
    with pytest.raises(ConvertError) as info:
        convert_rosbag([bag.path], ConvertSpec(topics=TopicsSpec(image="/chatter")),
                       tmp_path / "out")
    text = str(info.value)
    assert "/chatter has type std_msgs/String, not an image type" in text
    assert "its image topics are /camera/image" in text
    for accepted in ("sensor_msgs/Image", "sensor_msgs/msg/Image"):
        assert f"has type {accepted}" not in text


def test_an_unsupported_encoding_is_one_line_naming_it(tmp_path: Path) -> None:
    w = _AnyWriter(tmp_path / "yuv", "mcap")
    T = w.store.types
    for i in range(2):
        t = T0_NS + i * PERIOD_NS
        header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1,
                                                                                nanosec=0),
                                          frame_id="cam")
        w.write(IMAGE_TOPIC, "sensor_msgs/msg/Image", T["sensor_msgs/msg/Image"](
            header=header, height=4, width=4, encoding="nv21", is_bigendian=0, step=4,
            data=np.zeros(24, np.uint8)), t)
    w.close()
    with pytest.raises(ConvertError, match=r"^\S+yuv: /camera/image at \d+ ns: image encoding "
                       r"'nv21' is not supported; supported: rgb8|mono8.*32FC1$") as info:
        convert_rosbag([tmp_path / "yuv"], ConvertSpec(), tmp_path / "out")
    assert "\n" not in str(info.value)


def test_an_rvl_compressed_depth_is_one_line(tmp_path: Path) -> None:
    w = _AnyWriter(tmp_path / "rvl.bag", "ros1")
    T = w.store.types
    header = T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](
        sec=1, nanosec=0), frame_id="cam")
    w.write(IMAGE_TOPIC, "sensor_msgs/msg/CompressedImage", T["sensor_msgs/msg/CompressedImage"](
        header=header, format="16UC1; compressedDepth rvl", data=np.zeros(40, np.uint8)), T0_NS)
    w.close()
    with pytest.raises(ConvertError, match=r"format '16UC1; compressedDepth rvl' is not "
                       r"supported; supported formats: jpeg, png, 16UC1; compressedDepth png"):
        convert_rosbag([tmp_path / "rvl.bag"], ConvertSpec(), tmp_path / "out")


# --- the sync report is kept and shown -----------------------------------------------------------

def test_the_sync_report_is_in_the_metadata_and_vpa_info_shows_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = make_bag(tmp_path / "bag", frames=5, actions=True, action_lag_ns=30_000_000)
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC, action=ACTION_TOPIC),
                       sync=SyncSpec(max_age_s=0.08))
    convert_rosbag([bag.path], spec, tmp_path / "out")
    (path,) = list_episodes(tmp_path / "out")
    sync = EpisodeReader(path).facts.extra["sync"]
    assert (sync["matched"], sync["dropped"], sync["max_skew_ns"], sync["max_age_ns"]) == \
        (4, 0, 70_000_000, 80_000_000)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert ("sync        4 action(s) matched to 5 frames, 0 dropped, max age 70.0 ms "
            "(limit 80.0 ms, next_frame)") in out


def test_scene_is_what_frames_hold() -> None:
    # the corpus compares against datakit's scene: make sure it is not constant
    a, b = scene(0, SIDE, SIDE), scene(1, SIDE, SIDE)
    assert a.std() > 20 and np.abs(a.astype(int) - b).max() > 0


@pytest.mark.parametrize(("encoding", "schema_encoding", "match"), [
    ("protobuf", "protobuf", r"the protobuf schema 'foxglove.RawImage' of /camera/image does "
                             r"not load"),
    ("flatbuffer", "flatbuffer", r"/camera/image is in 'flatbuffer' with a 'foxglove.RawImage' "
                                 r"schema; this file's channels can be read in protobuf, json"),
])
def test_a_foxglove_channel_that_cannot_be_read_is_one_line(tmp_path: Path, encoding: str,
                                                            schema_encoding: str,
                                                            match: str) -> None:
    pytest.importorskip("google.protobuf")
    from mcap.writer import Writer

    path = tmp_path / "bad.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="vpa-tests")
        sid = w.register_schema("foxglove.RawImage", schema_encoding, b"not a schema")
        cid = w.register_channel(IMAGE_TOPIC, encoding, sid)
        for i in range(2):
            w.add_message(cid, log_time=T0_NS + i, data=b"\x00", publish_time=T0_NS + i)
        w.finish()
    (image,) = list_topics(path)
    assert image.role == "image" and image.detail.startswith("does not decode: ")
    with pytest.raises(ConvertError, match=match) as info:
        convert_rosbag([path], ConvertSpec(), tmp_path / "out")
    assert "\n" not in str(info.value)
