"""The LeRobot v3 export, read back with plain pyarrow."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from vpa.cli import main
from vpa.constants import STREAM_EXECUTION, STREAM_LABELLED, STREAM_OBSERVATION
from vpa.data.build import BuildConfig, build_index
from vpa.data.index import DatasetIndex
from vpa.errors import DatasetError
from vpa.export.lerobot import KEY_CONTEXT, KEY_IMAGE, QUANTILE_KEYS, export_lerobot
from vpa.log import EpisodeFacts, EpisodeWriter


@pytest.fixture
def dataset(tmp_dataset: Path, make_episode) -> Path:
    for seed in range(4):
        make_episode(tmp_dataset, stream=STREAM_LABELLED, steps=5, seed=seed, size=64)
    make_episode(tmp_dataset, stream=STREAM_OBSERVATION, steps=3, size=64)
    build_index(tmp_dataset, config=BuildConfig(val_fraction=0.25))
    return tmp_dataset


def _frames_of(table) -> np.ndarray:
    """RGB uint8 frames of the data table's camera column."""
    return np.stack([cv2.imdecode(np.frombuffer(v["bytes"], np.uint8), cv2.IMREAD_COLOR)[
        :, :, ::-1] for v in table.column(KEY_IMAGE).to_pylist()])


def test_export_layout_counts_shapes_and_stats(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "lerobot"
    info = export_lerobot(dataset, out, fps=10)
    meta = json.loads((out / "meta" / "info.json").read_text())
    assert meta == info
    assert meta["codebase_version"] == "v3.0"
    # default: the labelled frames only (4 episodes x 4 frames with an action); the
    # observation episode and each episode's last frame are left out
    assert (meta["total_episodes"], meta["total_frames"], meta["total_tasks"]) == (4, 16, 1)
    assert meta["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert meta["features"][KEY_IMAGE] == {
        "dtype": "image", "shape": [64, 64, 3], "names": ["height", "width", "channels"]}
    assert "vpa.has_action" not in meta["features"]
    assert meta["features"]["action"]["shape"] == [2]
    assert meta["features"]["action"]["names"] == ["dx_m", "dy_m"]
    n_train, n_val = (int(x) for x in meta["splits"]["val"].split(":"))
    assert meta["splits"]["train"] == f"0:{n_train}" and n_val == 4

    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    assert data.num_rows == 16
    assert data.column("index").to_pylist() == list(range(16))
    assert data.schema.field(KEY_IMAGE).type.names == ["bytes", "path"]
    assert "vpa.has_action" not in data.schema.names

    episodes = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    rows = episodes.to_pylist()
    assert [r["episode_index"] for r in rows] == list(range(4))
    assert [r["length"] for r in rows] == [4, 4, 4, 4]
    assert all(r["dataset_to_index"] - r["dataset_from_index"] == r["length"] for r in rows)
    assert all(r["vpa.from_step"] == 0 for r in rows)
    idx = DatasetIndex.open(dataset)
    ids = idx.column("episode_id", "episodes").tolist()
    acts = np.stack(data.column("action").to_numpy(zero_copy_only=False))
    frames = _frames_of(data)
    for r in rows:  # every exported frame and action is the index's, step for step
        src = ids.index(r["vpa.episode_id"])
        want = idx.frame_rows(src)[: r["length"]]
        got = slice(r["dataset_from_index"], r["dataset_to_index"])
        np.testing.assert_array_equal(frames[got], idx.frames[want])
        np.testing.assert_allclose(acts[got], np.stack(
            [idx.column(c)[want] for c in idx.action_columns], 1), rtol=1e-6)
    assert np.all(np.isfinite(acts))
    ep0 = data.filter(np.asarray(data.column("episode_index")) == 0)
    assert ep0.column("frame_index").to_pylist() == list(range(rows[0]["length"]))
    np.testing.assert_allclose(ep0.column("timestamp").to_numpy(),
                               np.arange(rows[0]["length"]) / 10, rtol=1e-6)

    stats = json.loads((out / "meta" / "stats.json").read_text())
    np.testing.assert_allclose(stats["action"]["mean"], acts.mean(0), rtol=1e-5)
    np.testing.assert_allclose(stats["action"]["max"], acts.max(0), rtol=1e-5)
    np.testing.assert_allclose(stats["action"]["q50"], np.quantile(acts, 0.5, axis=0),
                               rtol=1e-5)
    assert stats["action"]["count"] == [16]
    pixels = frames.reshape(-1, 3).astype(np.float64)
    np.testing.assert_allclose(np.array(stats[KEY_IMAGE]["mean"]).ravel(),
                               pixels.mean(0) / 255, rtol=1e-6)
    np.testing.assert_allclose(np.array(stats[KEY_IMAGE]["std"]).ravel(),
                               pixels.std(0) / 255, rtol=1e-6)
    for key, q in zip(QUANTILE_KEYS, (0.01, 0.10, 0.50, 0.90, 0.99), strict=True):
        got_q = np.array(stats[KEY_IMAGE][key])
        assert got_q.shape == (3, 1, 1)
        np.testing.assert_allclose(got_q.ravel(), np.quantile(pixels, q, axis=0,
                                   method="inverted_cdf") / 255, atol=1e-9)
        assert key in stats["action"] and key in stats["timestamp"]
    assert np.all(np.diff([stats["action"][k][0] for k in QUANTILE_KEYS]) >= 0)
    assert "stats/action/q99" in episodes.schema.names

    tasks = pq.read_table(out / "meta" / "tasks.parquet")
    assert tasks.column("task").to_pylist() == ["manipulate the two-block"]
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]


def test_export_embeds_hugging_face_features(dataset: Path, tmp_path: Path) -> None:
    export_lerobot(dataset, tmp_path / "e")
    schema = pq.read_schema(tmp_path / "e" / "data" / "chunk-000" / "file-000.parquet")
    features = json.loads(schema.metadata[b"huggingface"])["info"]["features"]
    # exactly the table's columns, in order; images decode as datasets.Image
    assert list(features) == schema.names
    assert features[KEY_IMAGE] == {"_type": "Image"}
    assert features["action"] == {"feature": {"dtype": "float32", "_type": "Value"},
                                  "length": 2, "_type": "Sequence"}
    assert features["observation.state"]["length"] == 3
    assert features["timestamp"] == {"dtype": "float32", "_type": "Value"}
    assert features["next.done"] == {"dtype": "bool", "_type": "Value"}


def test_export_with_observations_keeps_every_frame(dataset: Path, tmp_path: Path) -> None:
    info = export_lerobot(dataset, tmp_path / "all", observations=True)
    assert (info["total_episodes"], info["total_frames"]) == (5, 23)
    assert info["features"]["vpa.has_action"]["dtype"] == "bool"
    data = pq.read_table(tmp_path / "all" / "data" / "chunk-000" / "file-000.parquet")
    has = np.asarray(data.column("vpa.has_action"))
    acts = np.stack(data.column("action").to_numpy(zero_copy_only=False))
    assert has.sum() == 16 and np.all(acts[~has] == 0)
    stats = json.loads((tmp_path / "all" / "meta" / "stats.json").read_text())
    assert stats["action"]["count"] == [16]  # the zeros of frames without an action are not
    np.testing.assert_allclose(stats["action"]["mean"], acts[has].mean(0), rtol=1e-5)


def test_export_splits_an_episode_at_a_hole_in_its_actions(tmp_dataset: Path,
                                                           tmp_path: Path) -> None:
    facts = EpisodeFacts(episode_id="holes", stream=STREAM_LABELLED, domain="two-block",
                         source="sim", action_names=("dx_m", "dy_m"), image_shape=(8, 8, 3))
    with EpisodeWriter(tmp_dataset, facts) as w:
        for t in range(8):
            w.image(t, np.full((8, 8, 3), t * 20, np.uint8), log_time_ns=t + 1)
            if t not in (3, 7):  # no action at 3 (a dropped message) nor at the last frame
                w.action(t, np.array([t, 1.0]), log_time_ns=t + 1)
    build_index(tmp_dataset)
    export_lerobot(tmp_dataset, tmp_path / "e")
    rows = pq.read_table(tmp_path / "e" / "meta" / "episodes" / "chunk-000" /
                         "file-000.parquet").to_pylist()
    assert [(r["vpa.from_step"], r["length"]) for r in rows] == [(0, 3), (4, 3)]
    data = pq.read_table(tmp_path / "e" / "data" / "chunk-000" / "file-000.parquet")
    acts = np.stack(data.column("action").to_numpy(zero_copy_only=False))
    assert acts[:, 0].tolist() == [0, 1, 2, 4, 5, 6]
    assert data.column("frame_index").to_pylist() == [0, 1, 2, 0, 1, 2]


def test_export_refuses_when_nothing_has_an_action(tmp_dataset: Path, tmp_path: Path,
                                                   make_episode) -> None:
    make_episode(tmp_dataset, stream=STREAM_OBSERVATION, steps=3, size=16)
    build_index(tmp_dataset)
    with pytest.raises(DatasetError, match="--with-observations"):
        export_lerobot(tmp_dataset, tmp_path / "e")
    assert not (tmp_path / "e").exists()
    assert export_lerobot(tmp_dataset, tmp_path / "e", observations=True)["total_frames"] == 3


def test_export_streams_context_and_refusals(dataset: Path, tmp_path: Path,
                                             make_episode) -> None:
    info = export_lerobot(dataset, tmp_path / "lab", streams=[STREAM_LABELLED], task="poke")
    assert info["total_episodes"] == 4 and info["total_frames"] == 16
    with pytest.raises(DatasetError, match="not an empty folder"):
        export_lerobot(dataset, tmp_path / "lab")
    make_episode(dataset, stream=STREAM_EXECUTION, steps=3, size=64)
    with pytest.raises(DatasetError, match="run `vpa build"):
        export_lerobot(dataset, tmp_path / "x")
    build_index(dataset)
    info = export_lerobot(dataset, tmp_path / "ex", streams=[STREAM_EXECUTION])
    assert KEY_CONTEXT in info["features"] and KEY_CONTEXT.startswith("observation.images.")
    assert not [p for p in tmp_path.iterdir() if ".partial" in p.name]


def test_cli_export(dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", "lerobot", str(dataset), "--out", str(tmp_path / "e"),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["total_frames"] == 16
    assert main(["export", "lerobot", str(dataset), "--out", str(tmp_path / "o"),
                 "--with-observations", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["total_frames"] == 23
    assert (tmp_path / "e" / "meta" / "stats.json").is_file()
