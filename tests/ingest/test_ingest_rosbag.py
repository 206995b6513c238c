"""Converting real bags (ROS1, ROS2 sqlite3 and mcap, folder or single file) into episodes."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
from support.datakit import (
    ACTION_TOPIC,
    IMAGE_TOPIC,
    PERIOD_NS,
    RESET_TOPIC,
    STORAGES,
    T0_NS,
    files_of,
    make_bag,
)

from vpa.cli import main
from vpa.constants import STREAM_LABELLED, STREAM_OBSERVATION, TOPIC_CONTEXT
from vpa.errors import ConvertError, SpecError
from vpa.ingest.convert_spec import ConvertSpec, EpisodesSpec, SyncSpec, TopicsSpec
from vpa.ingest.preprocess import Preprocess
from vpa.ingest.rosbag import _parse_raw_image, convert_rosbag
from vpa.log import EpisodeReader
from vpa.log.dataset import list_episodes, list_partials


def spec_for(action: bool = False, **episodes: object) -> ConvertSpec:
    return ConvertSpec(name="test", domain="rope",
                       topics=TopicsSpec(image=IMAGE_TOPIC, action=ACTION_TOPIC if action else ""),
                       episodes=EpisodesSpec(**episodes))  # type: ignore[arg-type]


def expected(frame: np.ndarray, spec: ConvertSpec) -> np.ndarray:
    return spec.preprocess(frame)


@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "mono8", "compressed"])
def test_every_storage_and_encoding_round_trips_pixels_and_times(tmp_path: Path, storage: str,
                                                                  encoding: str) -> None:
    bag = make_bag(tmp_path / "bag", storage=storage, encoding=encoding, frames=4)
    spec = spec_for()
    report = convert_rosbag([bag.path], spec, tmp_path / "out")
    assert report.written == 1 and report.frames == 4
    (path,) = list_episodes(tmp_path / "out")
    ep = EpisodeReader(path)
    assert ep.facts.stream == STREAM_OBSERVATION
    assert ep.facts.source == f"rosbag:{bag.path.name}"
    channels = 1 if encoding == "mono8" else 3
    assert ep.facts.image_shape == (64, 64, channels)
    steps, frames = ep.frames()
    assert steps.tolist() == [0, 1, 2, 3]
    for i, f in enumerate(frames):
        src = bag.frames[i][:, :, :1] if encoding == "mono8" else bag.frames[i]
        np.testing.assert_array_equal(f, expected(src, spec))
    # log times of the episode's messages are the bag times
    assert [m.log_time_ns for m in ep.messages("/observation/image")] == bag.times_ns
    assert ep.spec_text is not None and ep.spec_text == spec.to_toml()


@pytest.mark.parametrize("encoding", ["rgba8", "mono16", "compressed-jpeg"])
def test_other_encodings_decode(tmp_path: Path, encoding: str) -> None:
    bag = make_bag(tmp_path / "bag", storage="mcap", encoding=encoding, frames=2)
    convert_rosbag([bag.path], spec_for(), tmp_path / "out")
    (path,) = list_episodes(tmp_path / "out")
    _, frames = EpisodeReader(path).frames()
    want = expected(bag.frames[0][:, :, :1] if encoding == "mono16" else bag.frames[0],
                    spec_for())
    diff = np.abs(frames[0].astype(int) - want.astype(int))
    if encoding == "compressed-jpeg":  # lossy: close on average (edges of the square differ)
        assert diff.mean() < 3
    else:
        assert diff.max() == 0


@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
@pytest.mark.parametrize("action_type", ["float32", "float64", "twist"])
def test_actions_are_matched_past_only_and_reported(tmp_path: Path, storage: str,
                                                    action_type: str) -> None:
    # each action is published 30 ms after its frame: it led from frame i to i + 1
    bag = make_bag(tmp_path / "bag", storage=storage, frames=5, actions=True,
                   action_type=action_type, action_lag_ns=30_000_000)
    report = convert_rosbag([bag.path], spec_for(action=True), tmp_path / "out")
    (path,) = list_episodes(tmp_path / "out")
    ep = EpisodeReader(path)
    assert ep.facts.stream == STREAM_LABELLED
    steps, actions = ep.actions()
    assert steps.tolist() == [0, 1, 2, 3]
    if action_type == "twist":
        assert ep.facts.action_names == ("linear.x", "linear.y", "linear.z", "angular.x",
                                         "angular.y", "angular.z")
        np.testing.assert_allclose(actions, np.stack(bag.actions))
    else:
        assert ep.facts.action_names == ("data[0]", "data[1]")
        np.testing.assert_allclose(actions, np.stack(bag.actions), rtol=1e-6)
    assert [m.log_time_ns for m in ep.messages("/action")] == bag.action_times_ns
    sync = ep.facts.extra["sync"]
    assert sync["matched"] == 4 and sync["dropped"] == 0 and sync["frames"] == 5
    assert sync["max_skew_ns"] == PERIOD_NS - 30_000_000  # frame i+1 minus action i
    assert report.episodes[0].sync == sync


def test_max_age_drops_stale_actions(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "bag", frames=5, actions=True, action_lag_ns=10_000_000)
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC, action=ACTION_TOPIC),
                       sync=SyncSpec(max_age_s=0.095))  # actions are 90 ms old at frame i+1
    convert_rosbag([bag.path], spec, tmp_path / "out")
    ep = EpisodeReader(list_episodes(tmp_path / "out")[0])
    assert ep.actions()[0].tolist() == [0, 1, 2, 3]
    spec = dataclasses.replace(spec, sync=SyncSpec(max_age_s=0.05))
    with pytest.raises(ConvertError, match=r"episode 0 \(5 frames.*labelled without a single "
                       r"action: sync matched 0, dropped 4, 4 /poke message\(s\) during it, "
                       r"max age 0.05 s; raise \[sync\] max_age_s \(--max-age-s\)"):
        convert_rosbag([bag.path], spec, tmp_path / "out2")
    assert files_of(tmp_path / "out2") == []


def test_cli_refuses_a_labelled_episode_without_actions(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    bag = make_bag(tmp_path / "bag", frames=5, actions=True, action_lag_ns=30_000_000)
    code = main(["convert", "rosbag", str(bag.path), "--image-topic", IMAGE_TOPIC,
                 "--action-topic", ACTION_TOPIC, "--max-age-s", "0.01", "--out",
                 str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "sync matched 0, dropped 4" in err
    assert list_episodes(tmp_path / "out") == []


def test_this_frame_lookup_holds_the_command_at_each_frame(tmp_path: Path) -> None:
    # actions published 10 ms *before* the next frame... with this_frame, frame i takes the
    # action published before it (action i - 1)
    bag = make_bag(tmp_path / "bag", frames=4, actions=True, action_lag_ns=90_000_000)
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC, action=ACTION_TOPIC),
                       sync=SyncSpec(lookup="this_frame"))
    convert_rosbag([bag.path], spec, tmp_path / "out")
    steps, actions = EpisodeReader(list_episodes(tmp_path / "out")[0]).actions()
    assert steps.tolist() == [1, 2, 3]
    np.testing.assert_allclose(actions, np.stack(bag.actions[:3]), rtol=1e-6)


def test_reset_topic_gap_and_frame_count_cut_episodes(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", frames=9, resets_before=[3], gap_before=[6])
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC),
                       episodes=EpisodesSpec(reset_topic=RESET_TOPIC, gap_s=1.0))
    report = convert_rosbag([bag.path], spec, tmp_path / "out")
    assert [e.frames for e in report.episodes] == [3, 3, 3]
    spec2 = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC),
                        episodes=EpisodesSpec(max_frames=4, min_frames=2))
    report2 = convert_rosbag([bag.path], spec2, tmp_path / "out2")
    assert [e.frames for e in report2.episodes] == [4, 4] and report2.too_short == 1
    first = {EpisodeReader(p).facts.extra["episode_index"]: EpisodeReader(p)
             for p in list_episodes(tmp_path / "out2")}
    assert first[1].messages("/observation/image")[0].log_time_ns == bag.times_ns[4]


def test_stride_keeps_every_nth_frame(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", frames=6)
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC), episodes=EpisodesSpec(stride=2))
    convert_rosbag([bag.path], spec, tmp_path / "out")
    ep = EpisodeReader(list_episodes(tmp_path / "out")[0])
    assert [m.log_time_ns for m in ep.messages("/observation/image")] == bag.times_ns[::2]


def test_context_topic_becomes_the_context_image(tmp_path: Path) -> None:
    from support.datakit import _AnyWriter, image_msg, scene

    path = tmp_path / "ctx"
    w = _AnyWriter(path, "mcap")
    obstacles = scene(99)
    w.write("/obstacles", *image_msg(w.store, False, obstacles, "rgb8", T0_NS - 1, 0),
            T0_NS - 1)
    for i in range(3):
        t = T0_NS + i * PERIOD_NS
        w.write(IMAGE_TOPIC, *image_msg(w.store, False, scene(i), "rgb8", t, i), t)
    w.close()
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC, context="/obstacles"))
    convert_rosbag([path], spec, tmp_path / "out")
    ep = EpisodeReader(list_episodes(tmp_path / "out")[0])
    assert ep.messages(TOPIC_CONTEXT)[0].log_time_ns == T0_NS - 1
    np.testing.assert_array_equal(ep.context(), spec.preprocess(obstacles))


def test_preprocessing_from_the_spec_is_applied(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", frames=2)
    pre = Preprocess.from_dict({"steps": [{"op": "crop", "x": 10, "y": 0, "width": 60,
                                           "height": 60}, {"op": "grayscale"}]})
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC), preprocess=pre)
    convert_rosbag([bag.path], spec, tmp_path / "out")
    _, frames = EpisodeReader(list_episodes(tmp_path / "out")[0]).frames()
    assert frames.shape == (2, 64, 64, 1)
    np.testing.assert_array_equal(frames[1], pre(bag.frames[1]))


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_camera_size_jpegs_decode_at_reduced_scale_to_the_same_frames(
        tmp_path: Path, storage: str, monkeypatch: pytest.MonkeyPatch) -> None:
    import vpa.ingest.rosbag as rosbag_mod

    bag = make_bag(tmp_path / "a", storage=storage, encoding="compressed-jpeg", frames=3,
                   width=640, height=480)
    pre = Preprocess.from_dict({"steps": [{"op": "crop", "x": 80, "y": 0, "width": 480,
                                           "height": 480}]})
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC), preprocess=pre)
    factors: list[int] = []
    real = rosbag_mod.decode_jpeg_reduced

    def spy(data: object, factor: int) -> object:
        factors.append(factor)
        return real(data, factor)

    monkeypatch.setattr(rosbag_mod, "decode_jpeg_reduced", spy)
    convert_rosbag([bag.path], spec, tmp_path / "out")
    assert factors == [4, 4, 4]  # 480 -> 120 in the decoder, then 120 -> 64
    _, frames = EpisodeReader(list_episodes(tmp_path / "out")[0]).frames()
    for got, decoded, src in zip(frames, bag.frames, bag.sources, strict=True):
        full, truth = pre(decoded).astype(int), pre(src).astype(int)
        assert np.abs(got - full).mean() < 1.5  # the full decode's frame, to a grey level
        assert np.abs(got - truth).mean() <= np.abs(full - truth).mean() + 0.5


def test_converting_twice_skips_existing_episodes_and_never_rewrites(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", storage="ros1", frames=6, actions=True, resets_before=[3])
    spec = spec_for(action=True, reset_topic=RESET_TOPIC)
    out = tmp_path / "out"
    first = convert_rosbag([bag.path], spec, out)
    assert first.written == 2
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in list_episodes(out)}
    second = convert_rosbag([bag.path], spec, out)
    assert second.written == 0 and second.existing == 2
    assert [e.episode_id for e in second.episodes] == [e.episode_id for e in first.episodes]
    after = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in list_episodes(out)}
    assert after == before
    # another spec: other ids
    third = convert_rosbag([bag.path], spec_for(action=True), out)
    assert not {e.episode_id for e in third.episodes} & set(before)


@pytest.mark.parametrize("workers", [0, 2])
def test_worker_threads_do_not_change_the_result(tmp_path: Path, workers: int) -> None:
    bag = make_bag(tmp_path / "a", frames=9, actions=True, resets_before=[4])
    spec = spec_for(action=True, reset_topic=RESET_TOPIC)
    ref = convert_rosbag([bag.path], spec, tmp_path / "ref", workers=1)
    got = convert_rosbag([bag.path], spec, tmp_path / "got", workers=workers)
    assert [e.episode_id for e in got.episodes] == [e.episode_id for e in ref.episodes]
    for a, b in zip(list_episodes(tmp_path / "ref"), list_episodes(tmp_path / "got"),
                    strict=True):
        np.testing.assert_array_equal(EpisodeReader(a).frames()[1], EpisodeReader(b).frames()[1])
        np.testing.assert_array_equal(EpisodeReader(a).actions()[1],
                                      EpisodeReader(b).actions()[1])


def test_same_content_in_another_container_gives_the_same_ids(tmp_path: Path) -> None:
    ids = set()
    for storage in ("ros1", "sqlite3", "mcap"):
        bag = make_bag(tmp_path / storage, storage=storage, frames=3)
        ids |= {e.episode_id for e in convert_rosbag([bag.path], spec_for(),
                                                      tmp_path / "out").episodes}
    assert len(ids) == 1 and len(list_episodes(tmp_path / "out")) == 1


def test_a_partial_from_an_interrupted_run_is_replaced(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", frames=3)
    out = tmp_path / "out"
    (eid,) = [e.episode_id for e in convert_rosbag([bag.path], spec_for(), out).episodes]
    final = out / f"{eid}.mcap"
    final.rename(out / f"{eid}.mcap.partial")  # as if killed before publishing
    (out / f"{eid}.mcap.partial").write_bytes(b"\x89MCAP0\r\n cut short")
    report = convert_rosbag([bag.path], spec_for(), out)
    assert report.written == 1 and files_of(out) == [f"{eid}.mcap"]
    assert EpisodeReader(final).steps == 3


# --- bad input -----------------------------------------------------------------------------------

def test_missing_topic_lists_the_bags_topics(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", frames=2, extra_topics=True)
    spec = ConvertSpec(topics=TopicsSpec(image="/kinect/rgb"))
    with pytest.raises(ConvertError, match=r"no topic '/kinect/rgb'.*topics are: "
                       r"/camera/image \(sensor_msgs/msg/Image\), /chatter"):
        convert_rosbag([bag.path], spec, tmp_path / "out")
    assert files_of(tmp_path / "out") == []


def test_an_image_topic_of_another_type_is_refused(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", frames=2, extra_topics=True)
    spec = ConvertSpec(topics=TopicsSpec(image="/chatter"))
    with pytest.raises(ConvertError, match=r"/chatter has type std_msgs/msg/String, not an "
                       r"image type \(sensor_msgs/msg/Image, .*\); its image topics are "
                       "/camera/image$"):
        convert_rosbag([bag.path], spec, tmp_path / "out")


def test_an_action_topic_without_numbers_is_refused(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", frames=3, extra_topics=True)
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC, action="/chatter"))
    with pytest.raises(ConvertError, match="String has no numeric fields"):
        convert_rosbag([bag.path], spec, tmp_path / "out")
    assert files_of(tmp_path / "out") == []


def test_unknown_message_types_are_clear_errors(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg("uint8[] pixels\n", "acme_msgs/msg/Frame"))
    path = tmp_path / "custom"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/cam", "acme_msgs/msg/Frame", typestore=store)
        msg = store.types["acme_msgs/msg/Frame"](pixels=np.zeros(4, np.uint8))
        w.write(c, T0_NS, store.serialize_cdr(msg, "acme_msgs/msg/Frame"))
    with pytest.raises(ConvertError, match=r"/cam has type acme_msgs/msg/Frame, not an image "
                       r"type \(sensor_msgs/msg/Image, sensor_msgs/msg/CompressedImage, "
                       r"foxglove.RawImage, foxglove.CompressedImage\); the bag has no image"):
        convert_rosbag([path], ConvertSpec(topics=TopicsSpec(image="/cam")), tmp_path / "out")
    broken = tmp_path / "broken"  # a definition that does not match its recorded hash
    with Writer(broken, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/cam", "acme_msgs/msg/Frame", msgdef="", rihs01="RIHS01_00")
        w.write(c, T0_NS, b"\x00\x01\x00\x00")
    with pytest.raises(ConvertError, match=r"message definitions do not load .*acme_msgs"):
        convert_rosbag([broken], ConvertSpec(topics=TopicsSpec(image="/cam")), tmp_path / "out")
    assert files_of(tmp_path / "out") == []


@pytest.mark.parametrize("storage", ["ros1", "mcap-file", "db3-file"])
def test_truncated_bags_give_one_error_and_no_episode(tmp_path: Path, storage: str) -> None:
    bag = make_bag(tmp_path / "a", storage=storage, frames=6)
    data = bag.path.read_bytes()
    bag.path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ConvertError, match="truncated or corrupt") as info:
        convert_rosbag([bag.path], spec_for(), tmp_path / "out")
    assert "\n" not in str(info.value)
    assert list_episodes(tmp_path / "out") == [] and list_partials(tmp_path / "out") == []


def test_corruption_mid_bag_drops_the_episode_in_progress(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", storage="ros1", frames=20)
    data = bytearray(bag.path.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 2000] = b"\xab" * 2000
    bag.path.write_bytes(bytes(data))
    with pytest.raises(ConvertError, match=r"truncated or corrupt after \d+ messages .*0 "
                       "complete episode"):
        convert_rosbag([bag.path], spec_for(), tmp_path / "out")
    assert files_of(tmp_path / "out") == []


def test_images_that_change_size_are_refused_and_nothing_half_written(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", frames=5, size_change_at=3)
    with pytest.raises(ConvertError, match=r"image 3 at \d+ ns is 76x60x3, earlier images are "
                       r"80x60x3"):
        convert_rosbag([bag.path], spec_for(), tmp_path / "out")
    assert files_of(tmp_path / "out") == []


def test_episodes_completed_before_bad_input_are_kept_whole(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", frames=6, resets_before=[2], size_change_at=4)
    spec = spec_for(reset_topic=RESET_TOPIC)
    with pytest.raises(ConvertError, match="one size"):
        convert_rosbag([bag.path], spec, tmp_path / "out")
    (kept,) = list_episodes(tmp_path / "out")
    assert EpisodeReader(kept).steps == 2 and list_partials(tmp_path / "out") == []


def test_crop_that_does_not_fit_is_one_clear_error(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", frames=2)
    pre = Preprocess.from_dict({"steps": [{"op": "crop", "x": 50, "y": 0, "width": 64,
                                           "height": 60}]})
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC), preprocess=pre)
    with pytest.raises(ConvertError, match=r"crop x=50 y=0 64x60 does not fit a 80x60 image"):
        convert_rosbag([bag.path], spec, tmp_path / "out")


def test_without_an_image_topic_the_bags_one_image_topic_is_used(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "a", frames=3, extra_topics=True)
    report = convert_rosbag([bag.path], ConvertSpec(), tmp_path / "out")
    (path,) = list_episodes(tmp_path / "out")
    assert report.written == 1 and EpisodeReader(path).facts.extra["image_topic"] == IMAGE_TOPIC
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConvertError, match=r"no bag in it .* it holds nothing"):
        convert_rosbag([tmp_path / "empty"], ConvertSpec(), tmp_path / "o2")
    with pytest.raises(SpecError, match="no bag to convert"):
        convert_rosbag([], ConvertSpec(), tmp_path / "o3")


def test_missing_bag(tmp_path: Path) -> None:
    with pytest.raises(ConvertError, match="no such bag"):
        convert_rosbag([tmp_path / "nope.bag"], spec_for(), tmp_path / "out")


# --- the fast Image parser agrees with rosbags --------------------------------------------------

@pytest.mark.parametrize("ros1", [True, False])
@pytest.mark.parametrize("frame_id", ["", "c", "camera_link"])
def test_raw_image_parser_matches_rosbags(ros1: bool, frame_id: str) -> None:
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    stamp = store.types["builtin_interfaces/msg/Time"](sec=5, nanosec=7)
    header = (store.types["std_msgs/msg/Header"](seq=3, stamp=stamp, frame_id=frame_id) if ros1
              else store.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id))
    data = np.arange(2 * 7 * 3, dtype=np.uint8)
    msg = store.types["sensor_msgs/msg/Image"](header=header, height=2, width=7,
                                               encoding="bgr8", is_bigendian=0, step=21,
                                               data=data)
    raw = (store.serialize_ros1(msg, "sensor_msgs/msg/Image") if ros1
           else store.serialize_cdr(msg, "sensor_msgs/msg/Image"))
    parsed = _parse_raw_image(memoryview(raw), ros1)
    assert parsed is not None
    h, w, enc, step, big, payload = parsed
    assert (h, w, enc, step, big) == (2, 7, "bgr8", 21, 0)
    assert bytes(payload) == data.tobytes()


# --- the command ---------------------------------------------------------------------------------

def test_cli_convert_rosbag_without_spec(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                         ) -> None:
    bag = make_bag(tmp_path / "a", frames=4, actions=True)
    out = tmp_path / "out"
    code = main(["convert", "rosbag", str(bag.path), "--image-topic", IMAGE_TOPIC,
                 "--action-topic", ACTION_TOPIC, "--domain", "rope", "--out", str(out),
                 "--json"])
    assert code == 0
    import json

    report = json.loads(capsys.readouterr().out)
    assert report["written"] == 1 and report["frames"] == 4
    ep = EpisodeReader(list_episodes(out)[0])
    assert ep.facts.domain == "rope" and ep.facts.stream == STREAM_LABELLED


def test_cli_convert_rosbag_with_spec_and_a_bad_topic(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    bag = make_bag(tmp_path / "a", frames=2)
    spec = tmp_path / "s.toml"
    spec.write_text('domain = "rope"\n[topics]\nimage = "/nope"\n')
    code = main(["convert", "rosbag", str(bag.path), "--spec", str(spec), "--out",
                 str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "no topic '/nope'" in err
    code = main(["convert", "rosbag", str(bag.path), "--spec", str(spec), "--image-topic",
                 IMAGE_TOPIC, "--out", str(tmp_path / "out")])
    assert code == 0 and len(list_episodes(tmp_path / "out")) == 1


def test_cli_list_topics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = make_bag(tmp_path / "a", frames=2, extra_topics=True)
    assert main(["convert", "rosbag", str(bag.path), "--list-topics"]) == 0
    out = capsys.readouterr().out
    assert "/camera/image  sensor_msgs/msg/Image  2" in out and "/chatter" in out
    assert main(["convert", "rosbag", str(bag.path), "--image-topic", IMAGE_TOPIC]) == 2
    assert "--out DIR is required" in capsys.readouterr().err
    assert not os.path.exists("x")
