"""The memory-mapped read of ROS 2 MCAP bags: the same messages in the same order as rosbags,
the same conversion, and rosbags wherever it does not apply."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from support.datakit import ACTION_TOPIC, IMAGE_TOPIC, RESET_TOPIC, make_bag

import vpa.ingest.rosbag as rosbag_mod
from vpa.errors import ConvertError
from vpa.ingest.convert_spec import ConvertSpec, EpisodesSpec, TopicsSpec
from vpa.ingest.mapped import mcap_file, mcap_messages, ros1_messages
from vpa.ingest.rosbag import convert_rosbag
from vpa.log import EpisodeReader
from vpa.log.dataset import list_episodes

STORE = get_typestore(Stores.ROS2_HUMBLE)


def _rosbags_order(path: Path) -> list[tuple[str, int, bytes]]:
    with AnyReader([path], default_typestore=STORE) as r:
        return [(c.topic, t, bytes(raw)) for c, t, raw in r.messages()]


def _fast_order(path: Path) -> list[tuple[str, int, bytes]]:
    with AnyReader([path], default_typestore=STORE) as r:
        file = mcap_file(path)
        assert file is not None
        stream = mcap_messages(file, r.connections)
        assert stream is not None
        return [(c.topic, t, bytes(raw)) for c, t, raw in stream]


def _write_mcap(path: Path, compression: CompressionType, times: list[tuple[str, int]],
                chunk_size: int = 2048) -> Path:
    """A ROS 2 MCAP file (cdr messages, ros2msg schemas) of Float64MultiArray messages on
    topics ``/a`` and ``/b`` at the given (topic, log time) in file order."""
    T = STORE.types
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    name = "std_msgs/msg/Float64MultiArray"
    text, _ = STORE.generate_msgdef(name, ros_version=2)
    with path.open("wb") as f:
        w = Writer(f, compression=compression, chunk_size=chunk_size)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(name=name, encoding="ros2msg", data=text.encode())
        channels = {t: w.register_channel(topic=t, message_encoding="cdr", schema_id=sid)
                    for t in ("/a", "/b")}
        for i, (topic, t) in enumerate(times):
            msg = T[name](layout=layout, data=np.arange(40, dtype=np.float64) + i)
            w.add_message(channels[topic], log_time=t, publish_time=t, sequence=i,
                          data=bytes(STORE.serialize_cdr(msg, name)))
        w.finish()
    return path


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD,
                                         CompressionType.LZ4])
def test_messages_in_rosbags_order_through_ties_disorder_and_overlapping_chunks(
        tmp_path: Path, compression: CompressionType) -> None:
    times = _times()
    path = _write_mcap(tmp_path / "x.mcap", compression, times)
    fast = _fast_order(path)
    assert len(fast) == len(times)
    assert fast == _rosbags_order(path)


def _times() -> list[tuple[str, int]]:
    rng = np.random.default_rng(0)
    times = []
    for i in range(120):  # mostly rising, with repeats and messages out of order
        t = 1_000 + 10 * i + int(rng.integers(-25, 25))
        times.append(("/a" if i % 3 else "/b", t))
        if i % 7 == 0:
            times.append(("/b" if i % 3 else "/a", t))  # a tie across topics
    return times


@pytest.mark.parametrize("compression", ["none", "bz2", "lz4"])
def test_ros1_messages_in_rosbags_order(tmp_path: Path, compression: str) -> None:
    from rosbags.rosbag1 import Writer as Writer1

    store = get_typestore(Stores.ROS1_NOETIC)
    T = store.types
    name = "std_msgs/msg/Float64MultiArray"
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    path = tmp_path / "x.bag"
    w = Writer1(path)
    if compression != "none":
        w.set_compression(getattr(Writer1.CompressionFormat, compression.upper()))
    w.chunk_threshold = 4096  # many chunks, overlapping in time
    w.open()
    conns = {t: w.add_connection(t, name, typestore=store) for t in ("/a", "/b")}
    times = _times()
    for i, (topic, t) in enumerate(times):
        msg = T[name](layout=layout, data=np.arange(40, dtype=np.float64) + i)
        w.write(conns[topic], t, store.serialize_ros1(msg, name))
    w.close()
    with AnyReader([path], default_typestore=store) as r:
        want = [(c.topic, t, bytes(raw)) for c, t, raw in r.messages(connections=r.connections)]
    with AnyReader([path], default_typestore=store) as r:
        stream = ros1_messages(r, r.connections)
        assert stream is not None
        got = [(c.topic, t, bytes(raw)) for c, t, raw in stream]
        # one topic alone, as the converter asks for a subset
        only_a = ros1_messages(r, [c for c in r.connections if c.topic == "/a"])
        assert only_a is not None
        assert [m[1] for m in only_a] == [t for topic, t, _ in want if topic == "/a"]
    assert len(got) == len(times) and got == want


@pytest.mark.parametrize("storage", ["ros1", "mcap", "mcap-file"])
@pytest.mark.parametrize(("encoding", "action_type"), [("rgb8", "float32"), ("bgr8", "twist"),
                                                        ("compressed-jpeg", "joint_state"),
                                                        ("rgb8", "pose_stamped")])
def test_conversion_is_the_same_as_through_rosbags(tmp_path: Path, storage: str, encoding: str,
                                                   action_type: str,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    bag = make_bag(tmp_path / "bag", storage=storage, encoding=encoding, frames=9,
                   actions=True, action_type=action_type, action_lag_ns=30_000_000,
                   resets_before=[4])
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC, action=ACTION_TOPIC),
                       episodes=EpisodesSpec(reset_topic=RESET_TOPIC))
    used: list[bool] = []
    name = "ros1_messages" if storage == "ros1" else "mcap_messages"
    real = getattr(rosbag_mod, name)

    def spy(source: Any, conns: Any) -> Any:
        stream = real(source, conns)
        used.append(stream is not None)
        return stream

    monkeypatch.setattr(rosbag_mod, name, spy)
    fast = convert_rosbag([bag.path], spec, tmp_path / "fast")
    assert used == [True]
    monkeypatch.setattr(rosbag_mod, name, lambda source, conns: None)
    slow = convert_rosbag([bag.path], spec, tmp_path / "slow")
    assert [e.episode_id for e in fast.episodes] == [e.episode_id for e in slow.episodes]
    assert fast.messages == slow.messages and len(fast.episodes) == 2
    for a, b in zip(list_episodes(tmp_path / "fast"), list_episodes(tmp_path / "slow"),
                    strict=True):
        ea, eb = EpisodeReader(a), EpisodeReader(b)
        np.testing.assert_array_equal(ea.frames()[1], eb.frames()[1])
        np.testing.assert_array_equal(ea.actions()[1], eb.actions()[1])
        assert ea.facts.extra["sync"] == eb.facts.extra["sync"]


def test_what_it_does_not_handle_goes_to_rosbags(tmp_path: Path) -> None:
    path = _write_mcap(tmp_path / "x.mcap", CompressionType.NONE, [("/a", 5), ("/b", 6)])
    with AnyReader([path], default_typestore=STORE) as r:
        conns = r.connections
        cut = tmp_path / "cut.mcap"
        data = path.read_bytes()
        cut.write_bytes(data[: len(data) // 2])  # no summary: rosbags' own scan
        assert mcap_messages(cut, conns) is None
        assert mcap_messages(tmp_path / "missing.mcap", conns) is None
        assert mcap_messages(path, [*conns, conns[0]]) is None  # two on one topic
    assert mcap_file(tmp_path) is None  # a folder without metadata.yaml
    sqlite = make_bag(tmp_path / "sq", storage="sqlite3", frames=2)
    assert mcap_file(sqlite.path) is None


def test_a_corrupt_chunk_is_one_line_and_keeps_the_episodes_before_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mcap.reader import make_reader

    from vpa.cli import main

    bag = make_bag(tmp_path / "bag", storage="mcap", frames=8, resets_before=[4], width=640,
                   height=480)  # several chunks
    file = mcap_file(bag.path)
    assert file is not None
    with file.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 1
    last = max(summary.chunk_indexes, key=lambda ci: ci.chunk_start_offset)
    # the last chunk's first record claims a length past the chunk's end
    first_record = last.chunk_start_offset + 9 + 28 + 4 + len(last.compression) + 8
    data = bytearray(file.read_bytes())
    data[first_record + 1 : first_record + 9] = (1 << 40).to_bytes(8, "little")
    file.write_bytes(bytes(data))
    spec = ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC),
                       episodes=EpisodesSpec(reset_topic=RESET_TOPIC))
    with pytest.raises(ConvertError, match=r"truncated or corrupt after \d+ messages .*; 1 "
                       r"complete episode\(s\) of it were kept"):
        convert_rosbag([bag.path], spec, tmp_path / "out")
    (kept,) = list_episodes(tmp_path / "out")
    assert EpisodeReader(kept).frames()[1].shape[0] == 4
    assert main(["convert", "rosbag", str(bag.path), "--image-topic", IMAGE_TOPIC,
                 "--out", str(tmp_path / "cli")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.parametrize("mode", ["MESSAGE", "FILE"])
def test_a_bag_compressed_by_rosbag2_is_read_by_rosbags(tmp_path: Path, mode: str) -> None:
    """rosbag2's own compression (each message, or the whole file, zstd) is undone by rosbags'
    reader; a mapped read would hand on the compressed bytes."""
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from support.datakit import expected_image, image_msg

    path = tmp_path / "bag"
    w = Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(getattr(CompressionMode, mode), CompressionFormat.ZSTD)
    w.open()
    conn = w.add_connection(IMAGE_TOPIC, "sensor_msgs/msg/Image", typestore=STORE)
    frames = []
    for i in range(3):
        src, want = expected_image(i, "rgb8", 64, 64)
        msgtype, msg = image_msg(STORE, False, src, "rgb8", 1_000_000_000 + i * 10**8, i)
        w.write(conn, 1_000_000_000 + i * 10**8, bytes(STORE.serialize_cdr(msg, msgtype)))
        frames.append(want)
    w.close()
    convert_rosbag([path], ConvertSpec(topics=TopicsSpec(image=IMAGE_TOPIC)), tmp_path / "out")
    (ep,) = list_episodes(tmp_path / "out")
    np.testing.assert_array_equal(EpisodeReader(ep).frames()[1], np.stack(frames))
