"""The cold read of episodes: the fast path gives what the full scan gives, and steps aside
for anything it does not expect."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from vpa.constants import STREAM_EXECUTION, STREAM_LABELLED, STREAM_OBSERVATION
from vpa.data.frames import EpisodeArrays, _read_fast, read_episode, read_episode_scanned
from vpa.errors import DatasetError
from vpa.log import EpisodeFacts, EpisodeWriter
from vpa.log.chunks import FastReadUnsupported, read_chunks


def _same(a: EpisodeArrays, b: EpisodeArrays) -> None:
    assert a.facts == b.facts and a.status == b.status
    np.testing.assert_array_equal(a.steps, b.steps)
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.states, b.states)
    assert (a.context is None) == (b.context is None)
    if a.context is not None:
        np.testing.assert_array_equal(a.context, b.context)


@pytest.mark.parametrize(("stream", "channels", "compression", "flush_every"), [
    (STREAM_LABELLED, 3, "lz4", 8), (STREAM_EXECUTION, 3, "zstd", 3),
    (STREAM_OBSERVATION, 1, "none", 1), (STREAM_LABELLED, 1, "zstd", 100)])
def test_fast_read_equals_the_full_scan(tmp_dataset: Path, make_episode, stream: str,
                                        channels: int, compression: str,
                                        flush_every: int) -> None:
    path = make_episode(tmp_dataset, stream=stream, steps=11, size=24, channels=channels,
                        compression=compression, flush_every=flush_every, seed=3)
    fast, full = _read_fast(path), read_episode_scanned(path)
    _same(fast, full)
    assert fast.frames[4].tolist() == make_episode.frame(4, 24, channels, 3).tolist()
    if stream != STREAM_OBSERVATION:
        np.testing.assert_allclose(fast.actions[:10], np.stack(
            [make_episode.action(t) for t in range(10)]))
        assert np.all(np.isnan(fast.actions[10]))


def test_other_pngs_and_bad_files_take_the_full_path(tmp_dataset: Path, make_episode) -> None:
    facts = EpisodeFacts(episode_id="adaptive", stream=STREAM_OBSERVATION, domain="rope",
                         source="test", image_shape=(16, 16, 3))
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (3, 16, 16, 3), dtype=np.uint8)
    with EpisodeWriter(tmp_dataset, facts) as w:
        for t, img in enumerate(images):  # libpng's adaptive filters (not only "up")
            ok, png = cv2.imencode(".png", img[:, :, ::-1])
            assert ok
            w.encoded_image(t, png.tobytes(), log_time_ns=t + 1)
    path = tmp_dataset / "adaptive.mcap"
    with pytest.raises(FastReadUnsupported, match="other filters"):
        _read_fast(path)
    np.testing.assert_array_equal(read_episode(path).frames, images)

    good = make_episode(tmp_dataset, steps=6, size=16)
    cut = tmp_dataset / "cut.mcap"
    cut.write_bytes(good.read_bytes()[:-40])
    with pytest.raises(FastReadUnsupported, match="magic"):
        read_chunks(cut)
    with pytest.raises(DatasetError, match="cut short or corrupt"):
        read_episode(cut)
    flipped = bytearray(good.read_bytes())
    flipped[len(flipped) // 2] ^= 0xFF
    bad = tmp_dataset / "flipped.mcap"
    bad.write_bytes(bytes(flipped))
    with pytest.raises(DatasetError):
        read_episode(bad)
