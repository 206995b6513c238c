"""Episodes open in other people's tools: rosbags' AnyReader and Rerun's own MCAP loader.

Rerun route (rerun-sdk 0.41, offline): the ``rerun`` CLI shipped in the wheel converts with its
MCAP importer (``rerun mcap convert EP.mcap -o EP.rrd``; ROS 2 ``CompressedImage`` becomes an
``EncodedImage`` on the entity named after the topic) and ``rerun.chunk.RrdReader`` reads the
``.rrd`` back. ``rerun.chunk.McapReader`` is the same importer in-process.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from vpa.cli import main
from vpa.constants import IMAGE_FRAME_ID, TOPIC_IMAGE, TOPIC_STATE
from vpa.log import EpisodeReader
from vpa.log.recover import recover

rerun_chunk = pytest.importorskip("rerun.chunk")


def _png_rgb(data: bytes, channels: int) -> np.ndarray:
    """Decode with OpenCV directly (not through vpa), as a viewer would."""
    buf = np.frombuffer(data, np.uint8)
    image = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE if channels == 1 else cv2.IMREAD_COLOR)
    if image is None:
        raise AssertionError("not a PNG")
    return image[:, :, None] if channels == 1 else image[:, :, ::-1]


@pytest.mark.parametrize("channels", [1, 3])
def test_anyreader_decodes_images_and_states(tmp_dataset: Path, make_episode,
                                             channels: int) -> None:
    path = make_episode(tmp_dataset, stream="labelled", steps=6, channels=channels, seed=3)
    with AnyReader([path]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections}[TOPIC_IMAGE] == (
            "sensor_msgs/msg/CompressedImage")
        images = [c for c in reader.connections if c.topic == TOPIC_IMAGE]
        got = []
        for conn, log_time, raw in reader.messages(connections=images):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            assert msg.format == "png" and msg.header.frame_id == IMAGE_FRAME_ID
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            assert stamp == log_time
            got.append(_png_rgb(bytes(msg.data), channels))
        states: list[Any] = [reader.deserialize(raw, conn.msgtype)
                  for conn, _, raw in reader.messages(
                      connections=[c for c in reader.connections if c.topic == TOPIC_STATE])]
    assert len(got) == 6
    for t, image in enumerate(got):
        np.testing.assert_array_equal(image, make_episode.frame(t, channels=channels, seed=3))
    assert [s.step for s in states] == list(range(6))
    np.testing.assert_allclose(np.stack([s.data for s in states]),
                               np.stack([make_episode.state(t, 3) for t in range(6)]))


def _rerun_binary() -> str:
    found = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(found).exists():
        pytest.skip("the rerun CLI of rerun-sdk is not installed")
    return found


def _entities(rrd: Path) -> dict[str, list]:
    """Non-static chunks of the recording, by entity path."""
    out: dict[str, list] = {}
    for chunk in rerun_chunk.RrdReader(rrd).stream().to_chunks():
        if not chunk.is_static:
            out.setdefault(chunk.entity_path, []).append(chunk)
    return out


def _image_blobs(chunks: list) -> list[bytes]:
    blobs = []
    for chunk in chunks:
        batch = chunk.to_record_batch()
        for cell in batch.column("EncodedImage:blob").to_pylist():
            blobs.append(bytes(cell[0]))
    return blobs


def test_rerun_mcap_convert_finds_the_images(tmp_dataset: Path, make_episode,
                                             tmp_path: Path) -> None:
    path = make_episode(tmp_dataset, stream="execution", steps=7, seed=1)
    rrd = tmp_path / "ep.rrd"
    proc = subprocess.run([_rerun_binary(), "mcap", "convert", str(path), "-o", str(rrd)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    entities = _entities(rrd)
    for topic, frames in (("/observation/image", 7), ("/plan/image", 7), ("/goal/image", 1),
                          ("/observation/context", 1)):
        assert sum(c.num_rows for c in entities[topic]) == frames, topic
    blobs = _image_blobs(entities[TOPIC_IMAGE])
    decoded = [_png_rgb(b, 3) for b in blobs]
    for t, image in enumerate(decoded):
        np.testing.assert_array_equal(image, make_episode.frame(t, seed=1))
    assert sum(c.num_rows for c in entities["/state"]) == 7
    assert sum(c.num_rows for c in entities["/action"]) == 6


def test_rerun_in_process_reader_agrees_with_vpa_info(tmp_dataset: Path, make_episode,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    path = make_episode(tmp_dataset, stream="execution", steps=9, flush_every=2)
    theirs = rerun_chunk.McapReader(path).info()
    assert main(["info", "--json", str(path)]) == 0
    ours = json.loads(capsys.readouterr().out)
    assert (ours["profile"], ours["library"]) == (theirs.profile, theirs.library)
    assert ours["message_count"] == theirs.message_count
    assert ours["schema_count"] == theirs.schema_count
    assert ours["channel_count"] == theirs.channel_count
    assert ours["attachment_count"] == theirs.attachment_count
    assert ours["metadata_count"] == theirs.metadata_count
    assert ours["layout"]["chunks"] == theirs.chunks.count > 1
    assert (ours["start_ns"], ours["end_ns"]) == (theirs.message_start_time_ns,
                                                  theirs.message_end_time_ns)
    assert {c["topic"]: c["messages"] for c in ours["channels"]} == {
        c.topic: c.message_count for c in theirs.channels}


def test_recovered_episode_opens_in_rerun(tmp_dataset: Path, make_episode,
                                          tmp_path: Path) -> None:
    partial = make_episode(tmp_dataset, stream="labelled", steps=5, finish=False)
    episode = recover(partial)
    assert EpisodeReader(episode).status == "recovered"
    info = rerun_chunk.McapReader(episode).info()
    assert info.summary_source == "embedded"  # a finished file, not one Rerun had to repair
    rrd = tmp_path / "rec.rrd"
    proc = subprocess.run([_rerun_binary(), "mcap", "convert", str(episode), "-o", str(rrd)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert sum(c.num_rows for c in _entities(rrd)[TOPIC_IMAGE]) == 5
