"""LeRobot v3 datasets in: our own export read back (images in parquet, or mp4 videos)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from vpa.cli import main
from vpa.constants import STREAM_EXECUTION, STREAM_LABELLED, STREAM_OBSERVATION
from vpa.data.build import build_index
from vpa.data.index import DatasetIndex
from vpa.errors import ConvertError
from vpa.export.lerobot import KEY_CONTEXT, KEY_IMAGE, export_lerobot
from vpa.ingest.convert_spec import ConvertSpec
from vpa.ingest.lerobot import convert_lerobot

DATA = Path("data") / "chunk-000" / "file-000.parquet"
EPISODES = Path("meta") / "episodes" / "chunk-000" / "file-000.parquet"


@pytest.fixture
def exported(tmp_dataset: Path, make_episode, tmp_path: Path) -> Path:
    for seed in range(3):
        make_episode(tmp_dataset, stream=STREAM_LABELLED, steps=6, seed=seed, size=64)
    make_episode(tmp_dataset, stream=STREAM_OBSERVATION, steps=4, size=64)
    build_index(tmp_dataset)
    export_lerobot(tmp_dataset, tmp_path / "lerobot")
    return tmp_path / "lerobot"


def _by_id(index: DatasetIndex) -> dict[str, int]:
    return {str(e): i for i, e in enumerate(index.column("episode_id", "episodes"))}


def _vectors(index: DatasetIndex, rows: np.ndarray, cols: list[str]) -> np.ndarray:
    return np.stack([index.column(c)[rows] for c in cols], 1)


def test_our_export_comes_back_frame_for_frame(exported: Path, tmp_dataset: Path,
                                               tmp_path: Path) -> None:
    out = tmp_path / "back"
    report = convert_lerobot(exported, ConvertSpec(domain="two-block"), out)
    assert report.written == 3 and report.frames == 15 and report.too_short == 0
    build_index(out)
    src, back = DatasetIndex.open(tmp_dataset), DatasetIndex.open(out)
    episodes = pq.read_table(exported / EPISODES).to_pylist()
    src_ids = _by_id(src)
    assert back.num_episodes == 3
    assert set(back.column("stream", "episodes")) == {STREAM_LABELLED}
    assert back.action_columns == ["action_dx_m", "action_dy_m"]
    # every imported episode matches the frames, actions and states of the source steps
    matched = 0
    for e in range(back.num_episodes):
        rows_b = back.frame_rows(e)
        for r in episodes:
            rows_s = src.frame_rows(src_ids[r["vpa.episode_id"]])[: r["length"]]
            if len(rows_s) == len(rows_b) and np.array_equal(back.frames[rows_b],
                                                             src.frames[rows_s]):
                np.testing.assert_allclose(_vectors(back, rows_b, back.action_columns),
                                           _vectors(src, rows_s, src.action_columns),
                                           rtol=1e-6, atol=1e-7)
                np.testing.assert_allclose(_vectors(back, rows_b, back.state_columns),
                                           _vectors(src, rows_s, src.state_columns),
                                           rtol=1e-6, atol=1e-6)
                matched += 1
    assert matched == 3
    # converting again finds every episode already there
    again = convert_lerobot(exported, ConvertSpec(domain="two-block"), out)
    assert (again.written, again.existing) == (0, 3)


def test_observations_stay_unlabelled_and_context_comes_in(tmp_dataset: Path, make_episode,
                                                           tmp_path: Path) -> None:
    make_episode(tmp_dataset, stream=STREAM_LABELLED, steps=4, size=16)
    make_episode(tmp_dataset, stream=STREAM_OBSERVATION, steps=3, size=16)
    build_index(tmp_dataset)
    export_lerobot(tmp_dataset, tmp_path / "all", observations=True)
    out = tmp_path / "back"
    report = convert_lerobot(tmp_path / "all", _spec16(), out)
    assert report.written == 2
    build_index(out)
    back = DatasetIndex.open(out)
    assert sorted(back.stream_counts().items()) == [(STREAM_LABELLED, 1),
                                                    (STREAM_OBSERVATION, 1)]
    has = back.column("has_action").astype(bool)
    assert has.sum() == 3  # the labelled episode's last frame has no action, as in the source

    make_episode(tmp_dataset, stream=STREAM_EXECUTION, steps=3, size=16)
    build_index(tmp_dataset)
    export_lerobot(tmp_dataset, tmp_path / "ex", streams=[STREAM_EXECUTION])
    convert_lerobot(tmp_path / "ex", _spec16(), tmp_path / "ctx", image_key=KEY_IMAGE,
                    context_key=KEY_CONTEXT)
    build_index(tmp_path / "ctx")
    ctx = DatasetIndex.open(tmp_path / "ctx")
    src = DatasetIndex.open(tmp_dataset)
    np.testing.assert_array_equal(ctx.context[0], src.context[0])


def _spec16() -> ConvertSpec:
    """A spec that keeps 16x16 frames as they are."""
    from vpa.ingest.preprocess import Preprocess

    return ConvertSpec(domain="two-block", preprocess=Preprocess.from_dict({"size": 16}))


def _to_video_dataset(root: Path, dest: Path) -> np.ndarray:
    """Rewrite an image export as LeRobot's video layout (one mp4 holding every episode);
    returns the frames written, RGB."""
    info = json.loads((root / "meta" / "info.json").read_text())
    data = pq.read_table(root / DATA)
    frames = np.stack([cv2.imdecode(np.frombuffer(v["bytes"], np.uint8), cv2.IMREAD_COLOR)
                       for v in data.column(KEY_IMAGE).to_pylist()])  # BGR
    video = dest / "videos" / KEY_IMAGE / "chunk-000" / "file-000.mp4"
    video.parent.mkdir(parents=True)
    w = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"mp4v"), info["fps"], (64, 64))
    assert w.isOpened()
    for f in frames:
        w.write(f)
    w.release()
    (dest / DATA).parent.mkdir(parents=True)
    pq.write_table(data.drop_columns([KEY_IMAGE]), dest / DATA)
    eps = pq.read_table(root / EPISODES)
    start = np.asarray(eps.column("dataset_from_index")) / info["fps"]
    end = np.asarray(eps.column("dataset_to_index")) / info["fps"]
    for name, values in ((f"videos/{KEY_IMAGE}/chunk_index", pa.array([0] * len(start))),
                         (f"videos/{KEY_IMAGE}/file_index", pa.array([0] * len(start))),
                         (f"videos/{KEY_IMAGE}/from_timestamp", pa.array(start)),
                         (f"videos/{KEY_IMAGE}/to_timestamp", pa.array(end))):
        eps = eps.append_column(name, values)
    (dest / EPISODES).parent.mkdir(parents=True)
    pq.write_table(eps, dest / EPISODES)
    info["features"][KEY_IMAGE]["dtype"] = "video"
    info["video_path"] = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    (dest / "meta" / "info.json").write_text(json.dumps(info))
    return frames[:, :, :, ::-1]


def test_video_dataset_decodes_each_episode_from_its_span(exported: Path,
                                                          tmp_path: Path) -> None:
    written = _to_video_dataset(exported, tmp_path / "video")
    out = tmp_path / "back"
    report = convert_lerobot(tmp_path / "video", ConvertSpec(domain="two-block"), out)
    assert report.written == 3 and report.frames == len(written) == 15
    build_index(out)
    back = DatasetIndex.open(out)
    cap = cv2.VideoCapture(str(tmp_path / "video" / "videos" / KEY_IMAGE / "chunk-000" /
                               "file-000.mp4"))
    decoded = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        decoded.append(img[:, :, ::-1])
    assert len(decoded) == 15
    # mp4v is lossy, so compare with the file's own decode: each imported episode is exactly
    # the decoded frames of its span of the file
    spans = [(r["dataset_from_index"], r["dataset_to_index"])
             for r in pq.read_table(exported / EPISODES).to_pylist()]
    found = set()
    for e in range(back.num_episodes):
        got = back.frames[back.frame_rows(e)]
        hits = [s for s in spans if s[1] - s[0] == len(got)
                and np.array_equal(got, np.stack(decoded[s[0]:s[1]]))]
        assert len(hits) == 1
        found.add(hits[0])
    assert found == set(spans)
    assert np.abs(np.stack(decoded).astype(int) - written).mean() < 20  # and it is the video


def test_bad_datasets_and_keys_are_named(exported: Path, tmp_path: Path) -> None:
    spec = ConvertSpec()
    with pytest.raises(ConvertError, match=r"no meta/info\.json; not a LeRobot dataset"):
        convert_lerobot(tmp_path, spec, tmp_path / "o")
    with pytest.raises(ConvertError, match=r"image key 'observation.image' is not a camera; "
                       r"cameras are \['observation.images.camera'\]"):
        convert_lerobot(exported, spec, tmp_path / "o", image_key="observation.image")
    with pytest.raises(ConvertError, match=r"no feature 'act'; numeric features are "
                       r"\[.*'action'.*\] \(choose with --action-key"):
        convert_lerobot(exported, spec, tmp_path / "o", action_key="act")
    info = json.loads((exported / "meta" / "info.json").read_text())
    info["codebase_version"] = "v2.1"
    old = tmp_path / "old"
    (old / "meta").mkdir(parents=True)
    (old / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(ConvertError, match="only LeRobot v3 datasets"):
        convert_lerobot(old, spec, tmp_path / "o")
    assert not (tmp_path / "o").exists()  # nothing written for a refused source


def test_cli_convert_lerobot(exported: Path, tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    assert main(["convert", "lerobot", str(exported), "--out", str(out), "--domain",
                 "two-block", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["written"] == 3 and report["frames"] == 15
    assert len(list(out.glob("*.mcap"))) == 3
    assert main(["convert", "lerobot", str(exported), "--out", str(tmp_path / "obs"),
                 "--no-actions", "--json"]) == 0
    build_index(tmp_path / "obs")
    assert DatasetIndex.open(tmp_path / "obs").stream_counts() == {STREAM_OBSERVATION: 3}
    assert main(["convert", "lerobot", str(tmp_path), "--out", str(tmp_path / "x")]) == 2
    assert "not a LeRobot dataset" in capsys.readouterr().err
