"""Our LeRobot export read by the real lerobot 0.6.1, in its own environment.

Run with ``make interop-lerobot`` (builds ``.venv-lerobot``: Python 3.12, lerobot[dataset]
0.6.1, torch); ``VPA_LEROBOT_PYTHON`` names another interpreter that has them. The loading
runs in that interpreter (tools/interop/lerobot_load.py), offline; what it saw is compared
here with the episodes.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from vpa.constants import STREAM_EXECUTION, STREAM_LABELLED, STREAM_OBSERVATION
from vpa.data.build import build_index
from vpa.data.frames import read_episode
from vpa.data.index import DatasetIndex
from vpa.export.lerobot import KEY_CONTEXT, KEY_IMAGE, export_lerobot
from vpa.ingest.convert_spec import ConvertSpec
from vpa.ingest.lerobot import convert_lerobot

pytestmark = pytest.mark.interop

ROOT = Path(__file__).resolve().parents[2]
PYTHON = Path(os.environ.get("VPA_LEROBOT_PYTHON", ROOT / ".venv-lerobot" / "bin" / "python"))


def _load(export: Path, tmp_path: Path, *extra: str) -> tuple[dict[str, np.ndarray], dict]:
    if not PYTHON.is_file():
        pytest.skip(f"no lerobot environment at {PYTHON}; run `make interop-lerobot`")
    out = tmp_path / f"{export.name}.npz"
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1",
           "HF_HOME": str(tmp_path / "hf"), "PYTHONPATH": ""}
    run = subprocess.run([str(PYTHON), str(ROOT / "tools" / "interop" / "lerobot_load.py"),
                          str(export), str(out), *extra], env=env, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    z = np.load(out)
    return {k: z[k] for k in z.files}, json.loads(str(z["report"]))


def _expected(index: DatasetIndex, export: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames, actions and context frames of the export's episodes, from the index."""
    import pyarrow.parquet as pq

    ids = {str(e): i for i, e in enumerate(index.column("episode_id", "episodes"))}
    steps = index.column("step")
    ctx_rows = index.column("context_row", "episodes")
    rows, ctx = [], []
    for r in pq.read_table(next((export / "meta" / "episodes").glob("*/*.parquet"))).to_pylist():
        e = ids[r["vpa.episode_id"]]
        ep_rows = index.frame_rows(e)
        first = int(np.flatnonzero(steps[ep_rows] == r["vpa.from_step"])[0])
        rows.append(ep_rows[first : first + r["length"]])
        ctx += [ctx_rows[e]] * r["length"]
    every = np.concatenate(rows)
    acts = np.stack([index.column(c)[every] for c in index.action_columns], 1)
    return index.frames[every], acts.astype(np.float32), np.asarray(ctx)


@pytest.fixture
def dataset(tmp_dataset: Path, make_episode) -> Path:
    for seed in range(3):
        make_episode(tmp_dataset, stream=STREAM_LABELLED, steps=6, seed=seed, size=64)
    make_episode(tmp_dataset, stream=STREAM_OBSERVATION, steps=4, size=64)
    make_episode(tmp_dataset, stream=STREAM_EXECUTION, steps=4, seed=5, size=64)
    build_index(tmp_dataset)
    return tmp_dataset


def test_lerobot_reads_every_frame_and_action(dataset: Path, tmp_path: Path) -> None:
    export = tmp_path / "all"
    info = export_lerobot(dataset, export)
    seen, report = _load(export, tmp_path)
    frames, acts, _ = _expected(DatasetIndex.open(dataset), export)
    assert report["lerobot"] == "0.6.1"
    assert report["num_frames"] == info["total_frames"] == len(frames) == 18
    assert report["num_episodes"] == 4 and report["camera_keys"] == [KEY_IMAGE]
    np.testing.assert_array_equal(seen[f"frames/{KEY_IMAGE}"], frames)
    np.testing.assert_array_equal(seen["actions"], acts)
    # plain `datasets` decodes the images (the features are in the parquet), and so does
    # the streaming dataset, every frame
    assert report["plain_image_type"].endswith("ImageFile") and report[
        "plain_image_size"] == [64, 64]
    np.testing.assert_array_equal(seen["streamed"], frames)
    for key in ("q01", "q10", "q50", "q90", "q99"):
        assert key in report["stats_keys"]["action"]
        assert key in report["stats_keys"][KEY_IMAGE]


def test_lerobot_reads_the_context_camera(dataset: Path, tmp_path: Path) -> None:
    export = tmp_path / "ex"
    export_lerobot(dataset, export, streams=[STREAM_EXECUTION])
    seen, report = _load(export, tmp_path)
    index = DatasetIndex.open(dataset)
    frames, acts, ctx = _expected(index, export)
    assert sorted(report["camera_keys"]) == sorted([KEY_IMAGE, KEY_CONTEXT])
    np.testing.assert_array_equal(seen[f"frames/{KEY_IMAGE}"], frames)
    np.testing.assert_array_equal(seen[f"frames/{KEY_CONTEXT}"], index.context[ctx])
    np.testing.assert_array_equal(seen["actions"], acts)


def test_lerobots_video_conversion_comes_back_through_our_importer(dataset: Path,
                                                                    tmp_path: Path) -> None:
    export, video = tmp_path / "ex", tmp_path / "video"
    export_lerobot(dataset, export, streams=[STREAM_EXECUTION])
    seen, _ = _load(export, tmp_path, "--to-video", str(video))
    # lerobot's own tool found both cameras (they are under observation.images.*)
    assert sorted(k for k in seen if k.startswith("video/observation")) == sorted(
        [f"video/{KEY_IMAGE}", f"video/{KEY_CONTEXT}"])
    out = tmp_path / "back"
    report = convert_lerobot(video, ConvertSpec(domain="two-block"), out, image_key=KEY_IMAGE,
                             context_key=KEY_CONTEXT)
    assert report.written == 1
    ep = read_episode(next(out.glob("*.mcap")))
    mine = ep.frames
    theirs = seen[f"video/{KEY_IMAGE}"][seen["video/episode_index"] == ep.facts.extra[
        "episode_index"]]
    # the same AV1 stream decoded by OpenCV here and by lerobot (pyav/torchcodec) there:
    # equal up to the YUV -> RGB conversion of each decoder
    assert mine.shape == theirs.shape == (3, 64, 64, 3)
    assert np.abs(mine.astype(int) - theirs).mean() < 2.0
    src = DatasetIndex.open(dataset)
    acts = np.stack([src.column(c) for c in src.action_columns], 1)
    e = int(np.flatnonzero(src.column("stream", "episodes") == STREAM_EXECUTION)[0])
    np.testing.assert_allclose(ep.actions, acts[src.frame_rows(e)][:3], rtol=1e-6)
