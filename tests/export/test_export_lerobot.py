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
from vpa.export.lerobot import export_lerobot


@pytest.fixture
def dataset(tmp_dataset: Path, make_episode) -> Path:
    for seed in range(4):
        make_episode(tmp_dataset, stream=STREAM_LABELLED, steps=5, seed=seed, size=64)
    make_episode(tmp_dataset, stream=STREAM_OBSERVATION, steps=3, size=64)
    build_index(tmp_dataset, config=BuildConfig(val_fraction=0.25))
    return tmp_dataset


def test_export_layout_counts_shapes_and_stats(dataset: Path, tmp_path: Path,
                                               make_episode) -> None:
    out = tmp_path / "lerobot"
    info = export_lerobot(dataset, out, fps=10)
    meta = json.loads((out / "meta" / "info.json").read_text())
    assert meta == info
    assert meta["codebase_version"] == "v3.0"
    assert (meta["total_episodes"], meta["total_frames"], meta["total_tasks"]) == (5, 23, 1)
    assert meta["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert meta["features"]["observation.image"] == {
        "dtype": "image", "shape": [64, 64, 3], "names": ["height", "width", "channels"]}
    assert meta["features"]["action"]["shape"] == [2]
    assert meta["features"]["action"]["names"] == ["dx_m", "dy_m"]
    n_train, n_val = (int(x) for x in meta["splits"]["val"].split(":"))
    assert meta["splits"]["train"] == f"0:{n_train}" and n_val == 5

    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    assert data.num_rows == 23
    assert data.column("index").to_pylist() == list(range(23))
    assert data.schema.field("observation.image").type.names == ["bytes", "path"]
    first = data.column("observation.image")[0].as_py()
    img = cv2.imdecode(np.frombuffer(first["bytes"], np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.shape == (64, 64, 3)

    episodes = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    rows = episodes.to_pylist()
    assert [r["episode_index"] for r in rows] == list(range(5))
    assert sum(r["length"] for r in rows) == 23
    assert all(r["dataset_to_index"] - r["dataset_from_index"] == r["length"] for r in rows)
    idx = DatasetIndex.open(dataset)
    # frames of exported episode 0 are the index's frames of that episode, as PNG
    ids = idx.column("episode_id", "episodes").tolist()
    src = ids.index(rows[0]["vpa.episode_id"])
    want = idx.frames[idx.frame_rows(src)[0]]
    np.testing.assert_array_equal(img[:, :, ::-1], want)
    ep0 = data.filter(np.asarray(data.column("episode_index")) == 0)
    assert ep0.column("frame_index").to_pylist() == list(range(rows[0]["length"]))
    np.testing.assert_allclose(ep0.column("timestamp").to_numpy(),
                               np.arange(rows[0]["length"]) / 10, rtol=1e-6)

    # actions: the labelled steps carry them, the rest are zeros flagged has_action = false
    has = np.asarray(data.column("vpa.has_action"))
    acts = np.stack(data.column("action").to_numpy(zero_copy_only=False))
    assert has.sum() == 4 * 4 and np.all(acts[~has] == 0)
    stats = json.loads((out / "meta" / "stats.json").read_text())
    np.testing.assert_allclose(stats["action"]["mean"], acts[has].mean(0), rtol=1e-5)
    np.testing.assert_allclose(stats["action"]["max"], acts[has].max(0), rtol=1e-5)
    assert stats["action"]["count"] == [16]
    pixels = idx.frames[:].reshape(-1, 3) / 255.0
    np.testing.assert_allclose(np.array(stats["observation.image"]["mean"]).ravel(),
                               pixels.mean(0), rtol=1e-6)
    assert np.array(stats["observation.image"]["std"]).shape == (3, 1, 1)

    tasks = pq.read_table(out / "meta" / "tasks.parquet")
    assert tasks.column("task").to_pylist() == ["manipulate the two-block"]
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]


def test_export_streams_context_and_refusals(dataset: Path, tmp_path: Path,
                                             make_episode) -> None:
    info = export_lerobot(dataset, tmp_path / "lab", streams=[STREAM_LABELLED], task="poke")
    assert info["total_episodes"] == 4 and info["total_frames"] == 20
    with pytest.raises(DatasetError, match="not an empty folder"):
        export_lerobot(dataset, tmp_path / "lab")
    make_episode(dataset, stream=STREAM_EXECUTION, steps=3, size=64)
    with pytest.raises(DatasetError, match="run `vpa build"):
        export_lerobot(dataset, tmp_path / "x")
    build_index(dataset)
    info = export_lerobot(dataset, tmp_path / "ex", streams=[STREAM_EXECUTION])
    assert "observation.context" in info["features"]
    assert not [p for p in tmp_path.iterdir() if ".partial" in p.name]


def test_cli_export(dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", "lerobot", str(dataset), "--out", str(tmp_path / "e"),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["total_frames"] == 23
    assert (tmp_path / "e" / "meta" / "stats.json").is_file()
