"""One episode in, the saved .rrd read back with Rerun's reader: entities, frames, timelines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support.replay_kit import (
    STEP_NS,
    T0_NS,
    frame,
    read_rrd,
    rope_action,
    two_block_state,
    write_rope,
    write_two_block,
)

from vpa.log import EpisodeFacts, EpisodeReader, EpisodeWriter
from vpa.log.schema import decode_image_msg, decode_png
from vpa.replay import ReplayConfig, replay

# The shared factory's log times (tests/conftest.py).
FACTORY_T0_NS = 1_700_000_000_000_000_000
FACTORY_STEP_NS = 100_000_000


def test_labelled_episode_entities_frames_and_timelines(tmp_dataset: Path, make_episode,
                                                       rrd_out: Path) -> None:
    path = make_episode(tmp_dataset, stream="labelled", steps=5)
    result = replay(ReplayConfig(paths=(path,), save=rrd_out))
    rrd = read_rrd(rrd_out)

    eid = path.name.removesuffix(".mcap")
    root = f"/episodes/labelled/{eid}"
    assert rrd.application_id == "vpa" and rrd.recording_id == result.recording_id
    assert rrd.entities == {f"{root}/{p}" for p in (
        "observation/image", "observation/action", "state/x_m", "state/y_m", "state/z_m",
        "action/dx_m", "action/dy_m", "info")}
    obs = f"{root}/observation/image"
    assert rrd.rows(obs) == 5
    assert rrd.timelines(obs) == {"step", "log_time"}
    assert rrd.steps(obs) == [0, 1, 2, 3, 4]
    assert rrd.column(obs, "log_time") == [FACTORY_T0_NS + t * FACTORY_STEP_NS
                                           for t in range(5)]
    # The PNG bytes of the episode, untouched, and they decode to the frames written.
    stored = [bytes(decode_image_msg(m.data).data)
              for m in EpisodeReader(path).messages("/observation/image")]
    blobs = [bytes(b[0]) for b in rrd.column(obs, "EncodedImage:blob")]
    assert blobs == stored
    for t, blob in enumerate(blobs):
        np.testing.assert_array_equal(decode_png(blob, 3), make_episode.frame(t))
    assert {m[0] for m in rrd.column(obs, "EncodedImage:media_type")} == {"image/png"}
    # State: one series per column, the values written.
    assert rrd.scalars(f"{root}/state/y_m") == pytest.approx(
        [make_episode.state(t)[1] for t in range(5)])
    assert rrd.steps(f"{root}/action/dx_m") == [0, 1, 2, 3]  # one action fewer than frames
    assert f"{root}/info" in rrd.static
    assert result.frames == 5 and result.episodes[0].frames == 5


def test_observation_episode_has_frames_only(tmp_dataset: Path, make_episode,
                                             rrd_out: Path) -> None:
    path = make_episode(tmp_dataset, stream="observation", steps=3)
    replay(ReplayConfig(paths=(path,), save=rrd_out))
    rrd = read_rrd(rrd_out)
    root = f"/episodes/observation/{path.name.removesuffix('.mcap')}"
    assert rrd.entities == {f"{root}/observation/image", f"{root}/info"}
    assert rrd.rows(f"{root}/observation/image") == 3


def test_rope_grasp_to_drop_arrows_in_pixels(tmp_path: Path, rrd_out: Path) -> None:
    path = write_rope(tmp_path, steps=4)  # table 1.0 m seen by 16 px: 16 px per metre
    result = replay(ReplayConfig(paths=(path,), save=rrd_out))
    rrd = read_rrd(rrd_out)
    root = "/episodes/labelled/rope-0"
    arrows = f"{root}/observation/action"
    assert rrd.steps(arrows) == [0, 1, 2]
    assert rrd.column(arrows, "log_time") == [T0_NS + t * STEP_NS for t in range(3)]
    origins = np.array([o[0] for o in rrd.column(arrows, "Arrows2D:origins")])
    vectors = np.array([v[0] for v in rrd.column(arrows, "Arrows2D:vectors")])
    for t in range(3):
        gx, gy, dx, dy = rope_action(t)
        np.testing.assert_allclose(origins[t], [(gx + 0.5) * 16, (0.5 - gy) * 16], atol=1e-5)
        np.testing.assert_allclose(vectors[t], [(dx - gx) * 16, (gy - dy) * 16], atol=1e-5)
    assert rrd.rows(f"{root}/context/image") == 1
    blob = bytes(rrd.column(f"{root}/observation/image", "EncodedImage:blob")[2][0])
    np.testing.assert_array_equal(decode_png(blob, 1), frame(2, channels=1))
    ep = result.episodes[0]
    assert ep.arrows == "grasp_drop" and ep.coordinates == "env_params.table_size_m"
    assert not ep.warnings


def test_two_block_arrows_start_at_the_moved_block(tmp_path: Path, rrd_out: Path) -> None:
    path = write_two_block(tmp_path, steps=4)  # 1.5 m table, 64 px
    result = replay(ReplayConfig(paths=(path,), save=rrd_out))
    rrd = read_rrd(rrd_out)
    arrows = "/episodes/labelled/tb-0/observation/action"
    origins = np.array([o[0] for o in rrd.column(arrows, "Arrows2D:origins")])
    vectors = np.array([v[0] for v in rrd.column(arrows, "Arrows2D:vectors")])
    labels = [lab[0] for lab in rrd.column(arrows, "Arrows2D:labels")]
    px = 64 / 1.5
    for t in range(3):
        block = t % 2
        x, y = two_block_state(t)[2 * block : 2 * block + 2]
        np.testing.assert_allclose(origins[t], [(x + 0.75) * px, (0.75 - y) * px], atol=1e-4)
        assert labels[t].startswith(f"block {block}:")
    # 3 cm is ~1.4 px: drawn ×6 so it can be seen, and the labels say so.
    np.testing.assert_allclose(vectors[0], [0.03 * px * 6, 0.015 * px * 6], atol=1e-4)
    assert all("×6" in lab for lab in labels)
    assert "×6" in result.episodes[0].arrows


def test_normalised_coordinates_are_announced(tmp_path: Path, rrd_out: Path) -> None:
    path = write_rope(tmp_path, env_params={})
    seen: list[str] = []
    result = replay(ReplayConfig(paths=(path,), save=rrd_out), on_warning=seen.append)
    ep = result.episodes[0]
    assert ep.coordinates == "normalised"
    assert any("normalised coordinates" in w for w in seen)
    info = read_rrd(rrd_out).column("/episodes/labelled/rope-0/info", "TextDocument:text")
    assert "normalised" in info[0][0]
    # [-1, 1] spans the 16 px image: the grasp point (-0.25, 0.25) is at (6, 6).
    origins = read_rrd(rrd_out).column("/episodes/labelled/rope-0/observation/action",
                                       "Arrows2D:origins")
    np.testing.assert_allclose(origins[0][0], [6.0, 6.0], atol=1e-5)


def test_events_become_a_text_log(tmp_dataset: Path, make_episode, rrd_out: Path) -> None:
    path = make_episode(tmp_dataset, stream="execution", steps=3)
    replay(ReplayConfig(paths=(path,), save=rrd_out))
    rrd = read_rrd(rrd_out)
    events = f"/episodes/execution/{path.name.removesuffix('.mcap')}/events"
    texts = [t[0] for t in rrd.column(events, "TextLog:text")]
    assert [t.split()[0] for t in texts] == ["reset", "success"]
    assert rrd.steps(events) == [0, 2]
    assert [lv[0] for lv in rrd.column(events, "TextLog:level")] == ["INFO", "INFO"]


def test_odd_episode_ids_are_escaped_consistently(tmp_dataset: Path, make_episode,
                                                  rrd_out: Path) -> None:
    path = make_episode(tmp_dataset, stream="labelled", steps=2, episode_id="run 1+ü")
    result = replay(ReplayConfig(paths=(path,), save=rrd_out))
    root = result.episodes[0].root
    assert root == "/episodes/labelled/run\\ 1\\+ü"
    rrd = read_rrd(rrd_out)
    assert rrd.rows(f"{root}/observation/image") == 2
    assert {v.origin for v in rrd.views} >= {f"{root}/observation", f"{root}/state"}


def test_actions_no_drawer_knows_are_plotted_and_said(tmp_path: Path, rrd_out: Path) -> None:
    facts = EpisodeFacts(episode_id="arm", stream="labelled", domain="arm", source="robot",
                         action_names=("j0_rad", "j1_rad"), image_shape=(16, 16, 3))
    with EpisodeWriter(tmp_path, facts) as ep:
        for t in range(3):
            ep.image(t, frame(t))
            ep.action(t, [0.1 * t, -0.1 * t])
    result = replay(ReplayConfig(paths=(ep.path,), save=rrd_out))
    rrd = read_rrd(rrd_out)
    assert "/episodes/labelled/arm/observation/action" not in rrd.entities
    assert rrd.scalars("/episodes/labelled/arm/action/j1_rad") == pytest.approx([0, -0.1, -0.2])
    assert any("are not drawn" in w for w in result.episodes[0].warnings)
