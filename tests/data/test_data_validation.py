"""`vpa build` indexes the good episodes, names the refused ones, and exits 1 if any was."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from support.corrupt_kit import rewrite

from vpa.cli import main
from vpa.data.build import build_index
from vpa.data.index import PROVENANCE_FILE, DatasetIndex
from vpa.errors import DatasetError


@pytest.fixture
def mixed(tmp_dataset: Path, make_episode) -> Path:
    """Two good episodes and four bad ones."""
    good = make_episode(tmp_dataset, steps=4, seed=0)
    make_episode(tmp_dataset, steps=3, seed=1)
    src = tmp_dataset.parent / "src"
    src.mkdir()
    g = make_episode(src, steps=4, seed=2)
    rewrite(g, tmp_dataset / g.name, status={"steps": "4000000000"})
    g = make_episode(src, steps=4, seed=3)
    rewrite(g, tmp_dataset / g.name, episode={"image_shape": "[16, 16, 0]"})
    g = make_episode(src, steps=4, seed=4)
    rewrite(g, tmp_dataset / g.name, drop_messages=True, status={"steps": "0",
                                                                 "messages": "0"})
    shutil.copy(good, tmp_dataset / "copy-of-s0.mcap")
    return tmp_dataset


def test_build_skips_and_names_the_bad(mixed: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["build", str(mixed)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    refused = {line.split(": ", 2)[1].removeprefix("refused ") for line in err[:-1]}
    assert refused == {str(mixed / n) for n in (
        "copy-of-s0.mcap", "labelled-two-block-s2-n4.mcap", "labelled-two-block-s3-n4.mcap",
        "labelled-two-block-s4-n4.mcap")}
    text = "\n".join(err)
    assert "vpa.status steps = 4000000000, the file holds 4" in text
    assert "image_shape [16, 16, 0]" in text
    assert "holds no frame" in text
    assert "episode_id 'labelled-two-block-s0-n4' differs from the file name" in text
    assert err[-1] == "vpa build: 4 episode file(s) refused, not indexed"
    index = DatasetIndex.open(mixed)  # not stale: the refused files are known
    assert index.episodes.column("file").to_pylist() == [
        "labelled-two-block-s0-n4.mcap", "labelled-two-block-s1-n3.mcap"]
    assert index.frames.shape[0] == 7
    prov = json.loads((mixed / "index" / PROVENANCE_FILE).read_text())
    assert [r["file"] for r in prov["refused"]] == sorted(p.name for p in refused_paths(mixed))


def refused_paths(folder: Path) -> list[Path]:
    return [folder / n for n in ("copy-of-s0.mcap", "labelled-two-block-s2-n4.mcap",
                                 "labelled-two-block-s3-n4.mcap",
                                 "labelled-two-block-s4-n4.mcap")]


def test_a_refused_file_that_changes_makes_the_index_stale(mixed: Path) -> None:
    report = build_index(mixed)
    assert len(report.refused) == 4 and report.episodes == 2
    (mixed / "copy-of-s0.mcap").unlink()
    (mixed / "labelled-two-block-s2-n4.mcap").write_bytes(b"junk")
    with pytest.raises(DatasetError, match=r"stale \(1 changed episode file"):
        DatasetIndex.open(mixed)
    again = build_index(mixed)
    assert [name for name, _ in again.refused] == [p.name for p in refused_paths(mixed)[1:]]
    assert "not an MCAP file" in again.refused[0][1]
    DatasetIndex.open(mixed)


def test_nothing_valid_builds_nothing(tmp_dataset: Path, make_episode,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    g = make_episode(tmp_dataset.parent, steps=2)
    rewrite(g, tmp_dataset / g.name, status=None)
    assert main(["build", str(tmp_dataset)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"vpa build: error: {tmp_dataset}: every episode file was "
                              "refused (1), e.g. labelled-two-block-s0-n2.mcap: no vpa.status")
    assert not (tmp_dataset / "index").exists()


def test_index_that_is_a_file(tmp_dataset: Path, make_episode,
                              capsys: pytest.CaptureFixture[str]) -> None:
    make_episode(tmp_dataset, steps=2)
    (tmp_dataset / "index").write_text("mine")
    assert main(["build", str(tmp_dataset)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"vpa build: error: {tmp_dataset / 'index'} exists and is not a folder; "
                   "the index lives there: move that file aside and build again")
    assert (tmp_dataset / "index").read_text() == "mine"


def test_an_index_built_before_validation_is_not_reused(tmp_dataset: Path, make_episode) -> None:
    for seed in range(2):
        make_episode(tmp_dataset, steps=3, seed=seed)
    assert build_index(tmp_dataset).read == 2
    assert build_index(tmp_dataset).reused == 2  # incremental: nothing read again
    prov_path = tmp_dataset / "index" / PROVENANCE_FILE
    prov = json.loads(prov_path.read_text())
    del prov["refused"]  # as an index written before episodes were validated
    prov_path.write_text(json.dumps(prov))
    report = build_index(tmp_dataset)
    assert (report.read, report.reused) == (2, 0)  # every file validated again
    assert "refused" in json.loads(prov_path.read_text())


def test_the_fast_read_checks_what_the_full_read_checks(tmp_dataset: Path,
                                                        make_episode) -> None:
    from vpa.data.frames import _read_fast
    from vpa.log.chunks import FastReadUnsupported

    good = make_episode(tmp_dataset.parent, steps=3)
    assert len(_read_fast(good).steps) == 3  # our writer's files take the fast path
    for name, kwargs in [("status", {"status": {"steps": "9"}}),
                         ("id", {"episode": {"episode_id": "other"}}),
                         ("spec", {"episode": {"spec_sha256": "0" * 64}}),
                         ("none", {"status": None})]:
        folder = tmp_dataset / name
        folder.mkdir()
        bad = rewrite(good, folder / good.name, **kwargs)
        assert len(_read_fast(rewrite(good, folder / "ok.mcap", episode={
            "episode_id": "ok"})).steps) == 3  # the kit's copies take the fast path too
        with pytest.raises(FastReadUnsupported, match="inconsistent episode"):
            _read_fast(bad)
