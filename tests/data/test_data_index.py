"""The dataset index: tables, frame cache, stats, splits, provenance; incremental and atomic."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from vpa.cli import main
from vpa.constants import STREAM_EXECUTION, STREAM_LABELLED, STREAM_OBSERVATION
from vpa.data import build as index_mod
from vpa.data.build import BuildConfig, build_index
from vpa.data.index import DatasetIndex, file_sha256, index_sha256
from vpa.errors import DatasetError


@pytest.fixture
def dataset(tmp_dataset: Path, make_episode) -> Path:
    for seed in range(3):
        make_episode(tmp_dataset, stream=STREAM_LABELLED, steps=5, seed=seed)
    for seed in range(2):
        make_episode(tmp_dataset, stream=STREAM_OBSERVATION, steps=4, seed=seed)
    make_episode(tmp_dataset, stream=STREAM_EXECUTION, steps=3)
    return tmp_dataset


def index_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((folder / "index").iterdir())}


def test_tables_cache_and_provenance(dataset: Path, make_episode) -> None:
    report = build_index(dataset)
    assert (report.episodes, report.frames, report.read) == (6, 26, 6)
    assert report.streams == {"execution": 1, "labelled": 3, "observation": 2}
    idx = DatasetIndex.open(dataset)
    eps = idx.episodes.to_pylist()
    assert [e["file"] for e in eps] == sorted(p.name for p in dataset.glob("*.mcap"))
    assert [e["length"] for e in eps] == [3, 5, 5, 5, 4, 4]
    for e in eps:
        assert e["sha256"] == file_sha256(dataset / e["file"])
        seed = int(e["episode_id"].split("-s")[1].split("-")[0])
        rows = idx.frame_rows(e["episode"])
        assert rows[0] == e["frame_offset"]
        for k, r in enumerate(rows):
            np.testing.assert_array_equal(idx.frames[r], make_episode.frame(k, seed=seed))
    # transitions: one row per frame, next_frame within the episode, actions at t
    t = idx.transitions
    assert t.num_rows == 26 and idx.frames.shape == (26, 16, 16, 3)
    lab = eps[1]
    off = lab["frame_offset"]
    steps = t.column("step").to_pylist()[off : off + 5]
    assert steps == [0, 1, 2, 3, 4]
    nxt = idx.column("next_frame")[off : off + 5].tolist()
    assert nxt == [off + 1, off + 2, off + 3, off + 4, -1]
    dx = idx.column("action_dx_m")[off : off + 5]
    np.testing.assert_allclose(dx[:4], [make_episode.action(k)[0] for k in range(4)])
    assert np.isnan(dx[4]) and idx.column("has_action")[off : off + 5].tolist() == [True] * 4 + [
        False]
    assert idx.column("stream")[off] == STREAM_LABELLED
    assert idx.action_columns == ["action_dx_m", "action_dy_m"]
    assert idx.state_columns == ["state_x_m", "state_y_m", "state_z_m"]
    # the execution episode's context image is in the context cache
    ex = eps[0]
    assert ex["stream"] == STREAM_EXECUTION and ex["context_row"] == 0
    np.testing.assert_array_equal(idx.context[0], make_episode.frame(900))
    assert all(e["context_row"] == -1 for e in eps[1:])
    # provenance: the hash over the episodes' files, and every index file's hash
    prov = idx.provenance
    assert prov["index_sha256"] == index_sha256([e["file"] for e in eps],
                                                [e["sha256"] for e in eps])
    assert idx.index_sha256 == report.index_sha256
    for name, rec in prov["files"].items():
        assert file_sha256(dataset / "index" / name) == rec["sha256"]
    DatasetIndex.open(dataset, verify=True)


def test_stats_match_numpy(dataset: Path) -> None:
    build_index(dataset)
    idx = DatasetIndex.open(dataset)
    for col in idx.action_columns + idx.state_columns:
        v = idx.column(col)
        v = v[np.isfinite(v)]
        s = idx.stats["columns"][col]
        assert s["count"] == v.size
        np.testing.assert_allclose([s["mean"], s["std"], s["min"], s["max"]],
                                   [v.mean(), v.std(), v.min(), v.max()])
    assert idx.stats["action"]["columns"] == idx.action_columns


def test_splits_are_per_stream_and_deterministic(tmp_dataset: Path, make_episode) -> None:
    for seed in range(10):
        make_episode(tmp_dataset, stream=STREAM_LABELLED, steps=2, seed=seed)
        make_episode(tmp_dataset, stream=STREAM_OBSERVATION, steps=2, seed=seed)
    cfg = BuildConfig(seed=1, val_fraction=0.2)
    build_index(tmp_dataset, config=cfg)
    a = json.loads((tmp_dataset / "index" / "splits.json").read_text())
    idx = DatasetIndex.open(tmp_dataset)
    assert idx.stream_counts(idx.episode_mask("val")) == {"labelled": 2, "observation": 2}
    build_index(tmp_dataset, config=cfg, full=True)
    assert json.loads((tmp_dataset / "index" / "splits.json").read_text()) == a
    build_index(tmp_dataset, config=BuildConfig(seed=2, val_fraction=0.2))
    b = json.loads((tmp_dataset / "index" / "splits.json").read_text())
    assert b["val"] != a["val"] and len(b["val"]) == 4 and not set(b["val"]) & set(b["train"])


def test_incremental_build_reads_only_new_or_changed_and_equals_a_rebuild(
        dataset: Path, make_episode) -> None:
    build_index(dataset)
    # a new episode
    make_episode(dataset, stream=STREAM_LABELLED, steps=6, seed=7)
    r = build_index(dataset)
    assert (r.read, r.reused, r.rehashed) == (1, 6, 0)
    # a touched (same content) episode is hashed, not read
    some = sorted(dataset.glob("*.mcap"))[2]
    os.utime(some, ns=(some.stat().st_atime_ns, some.stat().st_mtime_ns + 10**9))
    r = build_index(dataset)
    assert (r.read, r.reused, r.rehashed) == (0, 7, 1)
    # a changed episode (same name, other content) is read again
    other = dataset.parent / "other"
    other.mkdir()
    src = make_episode(other, stream=STREAM_OBSERVATION, steps=4, seed=9,
                       episode_id=some.stem)
    shutil.copyfile(src, some)
    r = build_index(dataset)
    assert (r.read, r.reused) == (1, 6)
    # a removed episode
    sorted(dataset.glob("*.mcap"))[0].unlink()
    r = build_index(dataset)
    assert (r.read, r.removed, r.episodes) == (0, 1, 6)
    incremental = index_bytes(dataset)
    shutil.rmtree(dataset / "index")
    build_index(dataset)
    assert index_bytes(dataset) == incremental  # byte-identical after a rebuild
    assert set(incremental) == {"episodes.parquet", "transitions.parquet", "frames.npy",
                                "context.npy", "stats.json", "splits.json", "provenance.json"}


def test_an_up_to_date_index_is_left_untouched(dataset: Path) -> None:
    first = build_index(dataset)
    before = {p.name: p.stat().st_mtime_ns for p in (dataset / "index").iterdir()}
    again = build_index(dataset)
    assert {p.name: p.stat().st_mtime_ns for p in (dataset / "index").iterdir()} == before
    assert (again.read, again.reused, again.episodes) == (0, 6, 6)
    assert (again.index_sha256, again.streams) == (first.index_sha256, first.streams)
    # another split config is a rebuild, and so is --full
    assert build_index(dataset, config=BuildConfig(val_fraction=0.5)).reused == 6
    assert DatasetIndex.open(dataset).provenance["config"]["val_fraction"] == 0.5
    build_index(dataset, config=BuildConfig(val_fraction=0.5), full=True)
    assert (dataset / "index" / "provenance.json").stat().st_mtime_ns != before[
        "provenance.json"]


def _build_and_open(folder: str) -> int:
    counts = set()
    for _ in range(10):
        build_index(folder)
        counts.add(DatasetIndex.open(folder).num_episodes)
    return counts.pop() if len(counts) == 1 else -1


def test_builds_of_one_folder_from_several_processes_never_see_a_half_index(
        dataset: Path, make_episode) -> None:
    import concurrent.futures as cf
    import multiprocessing as mp

    build_index(dataset)
    make_episode(dataset, stream=STREAM_LABELLED, steps=5, seed=11)  # stale: all must build
    with cf.ProcessPoolExecutor(4, mp_context=mp.get_context("spawn")) as pool:
        counts = list(pool.map(_build_and_open, [str(dataset)] * 4))
    assert counts == [7] * 4


def test_a_stale_or_missing_index_says_run_vpa_build(dataset: Path, make_episode) -> None:
    with pytest.raises(DatasetError, match=r"has no index .*run `vpa build "):
        DatasetIndex.open(dataset)
    build_index(dataset)
    make_episode(dataset, stream=STREAM_OBSERVATION, steps=2, seed=42)
    with pytest.raises(DatasetError, match=r"stale \(1 new episode file\(s\).*run `vpa build"):
        DatasetIndex.open(dataset)
    DatasetIndex.open(dataset, check_fresh=False)
    build_index(dataset)
    (dataset / "index" / "frames.npy").write_bytes(b"short")
    with pytest.raises(DatasetError, match=r"frames\.npy is missing or has another size"):
        DatasetIndex.open(dataset)


def test_a_crash_while_building_never_leaves_a_valid_looking_index(
        dataset: Path, make_episode, monkeypatch: pytest.MonkeyPatch) -> None:
    build_index(dataset)
    make_episode(dataset, stream=STREAM_OBSERVATION, steps=2, seed=42)
    real = index_mod._write_bytes

    def crash(path: Path, data: bytes) -> dict:
        if path.name == "stats.json":
            raise OSError("disk full")
        return real(path, data)

    monkeypatch.setattr(index_mod, "_write_bytes", crash)
    with pytest.raises(OSError, match="disk full"):
        build_index(dataset)
    with pytest.raises(DatasetError, match="has no complete index"):
        DatasetIndex.open(dataset)
    monkeypatch.setattr(index_mod, "_write_bytes", real)
    r = build_index(dataset)  # the next build recovers (a full read: no valid previous index)
    assert r.read == 7 and DatasetIndex.open(dataset).num_episodes == 7
    assert not [p for p in (dataset / "index").iterdir() if ".tmp" in p.name]


def test_different_image_shapes_and_empty_folders_are_refused(tmp_dataset: Path,
                                                              make_episode) -> None:
    with pytest.raises(DatasetError, match="no episode files"):
        build_index(tmp_dataset)
    make_episode(tmp_dataset, steps=2, size=16)
    make_episode(tmp_dataset, steps=2, size=8, seed=1)
    with pytest.raises(DatasetError, match=r"different image shapes \(\(16, 16, 3\): 1"):
        build_index(tmp_dataset)
    with pytest.raises(DatasetError, match="not a dataset folder"):
        build_index(tmp_dataset / "nope")


def test_parquet_tables_read_with_plain_pyarrow(dataset: Path) -> None:
    build_index(dataset)
    t = pq.read_table(dataset / "index" / "transitions.parquet")
    assert {"episode", "step", "stream", "frame", "next_frame", "has_action",
            "action_dx_m", "state_z_m"} <= set(t.column_names)
    e = pq.read_table(dataset / "index" / "episodes.parquet")
    assert {"file", "sha256", "stream", "domain", "length", "mtime_ns", "size_bytes",
            "split"} <= set(e.column_names)


def test_cli_build(dataset: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["build", str(dataset), "--json", "--seed", "3"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["episodes"] == 6 and report["read"] == 6
    assert json.loads((dataset / "index" / "provenance.json").read_text())["config"]["seed"] == 3
    assert main(["build", str(dataset / "missing")]) == 2
    assert "not a dataset folder" in capsys.readouterr().err


def test_cli_build_takes_the_dotted_set_and_refuses_bad_values(
        dataset: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["build", str(dataset), "--set", "val_fraction=0.5", "--set", "seed=4"]) == 0
    config = json.loads((dataset / "index" / "provenance.json").read_text())["config"]
    assert config == {"seed": 4, "val_fraction": 0.5}
    capsys.readouterr()
    for args, match in ((["--set", "val_fraction=1.5"], "val_fraction"),
                        (["--val-fraction", "nan"], "val_fraction"),
                        (["--set", "split=2"], "seed, val_fraction")):
        assert main(["build", str(dataset), *args]) == 2, args
        err = capsys.readouterr().err
        assert err.startswith("vpa build: error: ") and err.count("\n") == 1, err
        assert match in err, err
    # nothing was rebuilt by the refused calls
    assert json.loads((dataset / "index" / "provenance.json").read_text())["config"] == config
