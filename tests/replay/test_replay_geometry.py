"""The world → pixel map, and columns cut into bounded chunks."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from support.replay_kit import frame, read_rrd

from vpa.log.schema import encode_png
from vpa.replay.geometry import ActionFrame, make_arrows, pixel_map
from vpa.replay.send import ColumnSender, media_type


@pytest.mark.parametrize(("params", "source", "corner"), [
    ({"image_extent_m": [0.0, 2.0, -1.0, 1.0]}, "env_params.image_extent_m", (0.0, 1.0)),
    ({"table_size_m": 1.6}, "env_params.table_size_m", (-0.8, 0.8)),
    ({"table_size": [2.0, 1.0]}, "env_params.table_size", (-1.0, 0.5)),
    ({"table_size_m": 1.6, "image_extent_m": [0, 1, 0, 1]}, "env_params.image_extent_m",
     (0.0, 1.0)),
])
def test_known_extent_maps_the_top_left_corner_to_pixel_zero(params: dict, source: str,
                                                              corner: tuple) -> None:
    pmap, warning = pixel_map(params, (64, 32, 3))
    assert (pmap.source, warning, pmap.normalised) == (source, "", False)
    np.testing.assert_allclose(pmap.points(np.array([corner])), [[0.0, 0.0]], atol=1e-12)
    # x right, y up: +x moves right, +y moves up (towards row 0).
    np.testing.assert_allclose(np.sign(pmap.vectors(np.array([[1.0, 1.0]]))), [[1, -1]])


@pytest.mark.parametrize(("params", "message"), [
    ({}, "no image_extent_m or table_size_m"),
    ({"table_size_m": -1}, "is not a positive size"),
    ({"table_size_m": True}, "is not a positive size"),
    ({"image_extent_m": [1, 0, 0, 1]}, "is not \\[x_min, x_max, y_min, y_max\\]"),
])
def test_unknown_extent_is_normalised_and_said(params: dict, message: str) -> None:
    pmap, warning = pixel_map(params, (16, 16, 1))
    assert pmap.normalised and pmap.source == "normalised"
    assert "normalised coordinates" in warning
    assert re.search(message, warning)
    np.testing.assert_allclose(pmap.points(np.array([[-1.0, 1.0], [1.0, -1.0]])),
                               [[0, 0], [16, 16]])


def test_image_columns_are_cut_into_bounded_chunks(rrd_out: Path) -> None:
    rec = rr.RecordingStream("vpa-test", recording_id="chunks")
    rec.save(rrd_out)
    sender = ColumnSender(rec, max_rows=2)
    blobs = [encode_png(frame(t)) for t in range(5)]
    sender.images("/x/image", np.arange(5), np.arange(5) * 1000, blobs)
    rec.send_blueprint(rr.blueprint.Blueprint(rr.blueprint.Spatial2DView(origin="/x")))
    rec.flush()
    rec.disconnect()
    rrd = read_rrd(rrd_out)
    assert [b.num_rows for b in rrd.batches["/x/image"]] == [2, 2, 1]
    assert rrd.steps("/x/image") == [0, 1, 2, 3, 4]
    assert [bytes(b[0]) for b in rrd.column("/x/image", "EncodedImage:blob")] == blobs
    assert sender.rows_sent == 5


def test_media_type_from_magic_bytes() -> None:
    assert media_type(encode_png(frame(0))) == "image/png"
    assert media_type(b"\xff\xd8\xff\xe0rest") == "image/jpeg"
    assert media_type(b"GIF89a") == ""


def _frame(action_names: tuple[str, ...], actions: np.ndarray, state_names: tuple[str, ...],
           states: np.ndarray) -> ActionFrame:
    pmap, _ = pixel_map({"table_size_m": 2.0}, (20, 20, 3))
    return ActionFrame(action_names, np.arange(len(actions)), actions, state_names,
                       np.arange(len(states)), states, pmap)


def test_displacement_without_a_block_position_starts_at_the_centre() -> None:
    arrows = make_arrows(_frame(("dx_m", "dy_m"), np.array([[1.0, 0.0], [0.0, 1.0]]),
                                ("x_m", "y_m"), np.array([[0.5, 0.5]])))  # state at step 0 only
    assert arrows is not None and arrows.kind == "displacement"
    np.testing.assert_allclose(arrows.origins, [[15.0, 5.0], [10.0, 10.0]])
    np.testing.assert_allclose(arrows.vectors, [[10.0, 0.0], [0.0, -10.0]])  # ≥ 8 px: as is
    assert arrows.note == ""
    assert arrows.warning.startswith("1 of 2 action arrows start at the image centre")


def test_unknown_actions_are_not_drawn() -> None:
    assert make_arrows(_frame(("torque",), np.ones((2, 1)), (), np.zeros((0, 0)))) is None
