"""Resume equals uninterrupted; what a run directory holds and where it came from."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import pyarrow.parquet as pq
import pytest
import torch
from support.train_kit import debug_config, record_into

from vpa import __version__
from vpa.data.index import DatasetIndex
from vpa.errors import TrainError
from vpa.train import TrainConfig, train
from vpa.train.checkpoint import CKPT_DIR, LAST, load

MODELS = ("cigan", "inverse", "classifier", "vae")


def weights(run: Path) -> dict[str, torch.Tensor]:
    return load(run / CKPT_DIR / LAST)["model"]


def metric_rows(run: Path) -> list[dict]:
    return pq.read_table(run / "metrics.parquet").to_pylist()


@pytest.mark.parametrize("model", MODELS)
def test_resume_equals_uninterrupted(model: str, block_wall: Path, tmp_path: Path) -> None:
    whole = train(debug_config(model, block_wall, tmp_path / "whole", epochs=2), progress=False)
    first = train(debug_config(model, block_wall, tmp_path / "parts", epochs=1), progress=False)
    assert first.epochs == 1 and first.resumed_from_epoch == 0
    rest = train(debug_config(model, block_wall, tmp_path / "parts", epochs=2), progress=False)
    assert rest.resumed_from_epoch == 1
    assert rest.steps == whole.steps == 2 * 3  # debug: 3 steps per epoch
    a, b = weights(tmp_path / "whole"), weights(tmp_path / "parts")
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a), [k for k in a if not torch.equal(a[k], b[k])]
    rows = metric_rows(tmp_path / "whole")
    assert rows == metric_rows(tmp_path / "parts")
    assert {r["epoch"] for r in rows} == {0, 1}
    assert {r["split"] for r in rows} == {"train", "val"}
    assert rest.final == whole.final
    again = train(debug_config(model, block_wall, tmp_path / "parts", epochs=2), progress=False)
    assert (again.steps, again.resumed_from_epoch, again.final) == (6, 2, whole.final)
    assert torch.equal(next(iter(weights(tmp_path / "parts").values())), next(iter(a.values())))
    # and training changed the weights at all: epoch 1 differs from epoch 0
    assert not all(torch.equal(a[k], weights_after_one(tmp_path, model, block_wall)[k])
                   for k in a if a[k].is_floating_point())


def weights_after_one(tmp_path: Path, model: str, dataset: Path) -> dict[str, torch.Tensor]:
    run = tmp_path / "one"
    if not run.exists():
        train(debug_config(model, dataset, run, epochs=1), progress=False)
    return weights(run)


def test_run_directory_and_provenance(block_wall: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    cfg = debug_config("cigan", block_wall, run, seed=3)
    result = train(cfg, progress=False)
    names = {p.name for p in run.iterdir()}
    assert names == {"config.json", "model.json", "provenance.json", "result.json",
                     "metrics.parquet", "losses.png", "checkpoints", "samples"}
    assert TrainConfig.from_dict(json.loads((run / "config.json").read_text())) == cfg
    index = DatasetIndex.open(block_wall)
    prov = json.loads((run / "provenance.json").read_text())
    ids = index.column("episode_id", "episodes")
    split = index.column("split", "episodes")
    assert prov["index_hash"] == index.index_sha256
    assert sorted(prov["train_episodes"]) == sorted(ids[split == "train"].tolist())
    assert sorted(prov["val_episodes"]) == sorted(ids[split == "val"].tolist())
    assert not set(prov["train_episodes"]) & set(prov["val_episodes"])
    assert prov["val_episodes"]  # a 10% split of 9 episodes still holds one per stream
    assert (prov["seed"], prov["vpa_version"], prov["domain"]) == (3, __version__, "block-wall")
    model_json = json.loads((run / "model.json").read_text())
    assert model_json["name"] == "cigan"
    assert model_json["config"] == json.loads(json.dumps(
        load(run / CKPT_DIR / LAST)["model_config"]))
    assert sorted(p.name for p in (run / "samples").iterdir()) == ["epoch_000.png",
                                                                   "epoch_001.png"]
    saved = json.loads((run / "result.json").read_text())
    assert saved == json.loads(json.dumps(result.to_dict()))
    assert set(result.final) >= {"q_roundtrip_l2", "prior_norm"}
    assert 0.0 <= result.data_wait_share < 1.0 and result.steps_per_s > 0
    names = {r["name"] for r in metric_rows(run) if r["split"] == "train"}
    assert {"d_loss", "g_loss", "g_info", "g_q_nll"} <= names
    panels = len({r["name"] for r in metric_rows(run)})
    picture = cv2.imread(str(run / "losses.png"))
    assert picture is not None  # a panel per metric, four to a row
    assert picture.shape == (26 + 170 * -(-panels // 4), 4 * 300, 3)
    grid = cv2.imread(str(run / "samples" / "epoch_001.png"))
    assert grid is not None  # a row of o and a row of o', 8 pairs, shown 3x
    assert grid.shape == (3 * (2 * 66 + 2), 3 * (8 * 66 + 2), 3)
    assert grid.std() > 0


def test_resume_refuses_other_config_or_data(block_wall: Path, tmp_path: Path) -> None:
    data = tmp_path / "data"
    shutil.copytree(block_wall, data)
    run = tmp_path / "run"
    train(debug_config("vae", data, run, epochs=1), progress=False)
    with pytest.raises(TrainError,
                       match=r"different config \(lr: 0.0002 there, 0.001 now\)"):
        train(debug_config("vae", data, run, epochs=2, lr=1e-3), progress=False)
    # a run begun before a config field existed (cigan_images) resumes with its default
    saved = json.loads((run / "config.json").read_text())
    del saved["cigan_images"]
    (run / "config.json").write_text(json.dumps(saved))
    again = train(debug_config("vae", data, run, epochs=2, threads=2), progress=False)
    assert again.resumed_from_epoch == 1  # threads may change on resume
    record_into(data, "block-wall-human", episodes=1, steps=4, wall="fixed")
    with pytest.raises(TrainError, match="another version of the dataset"):
        train(debug_config("vae", data, run, epochs=3), progress=False)


def test_resume_compares_the_model_it_rebuilds_not_the_overrides(block_wall: Path,
                                                                 tmp_path: Path) -> None:
    # A run trained with d_batchnorm=true, later resumed when the preset's default is another:
    # the same overrides would rebuild another model (a state_dict mismatch); say which
    # --set restores it, and accept other overrides that rebuild the same model.
    run = tmp_path / "run"
    train(debug_config("cigan", block_wall, run, epochs=1,
                       net={"d_batchnorm": True}), progress=False)
    with pytest.raises(TrainError, match=r"\(d_batchnorm; .*resume with --set "
                                         r"net.d_batchnorm=true, or choose another --out"):
        train(debug_config("cigan", block_wall, run, epochs=2,
                           net={"d_batchnorm": False}), progress=False)
    width = json.loads((run / "model.json").read_text())["config"]["width"]
    again = train(debug_config("cigan", block_wall, run, epochs=2,  # other overrides, same model
                               net={"d_batchnorm": True, "width": width}),
                  progress=False)
    assert again.resumed_from_epoch == 1


def test_resume_accepts_a_model_json_older_than_a_new_field(block_wall: Path,
                                                           tmp_path: Path) -> None:
    # A field added to the code after the run started (absent from its model.json) matches
    # when the rebuilt model has the field's default, and differs when it does not.
    run = tmp_path / "run"
    train(debug_config("cigan", block_wall, run, epochs=1), progress=False)
    path = run / "model.json"
    saved = json.loads(path.read_text())
    del saved["config"]["interp_fraction"]  # as a model.json written before the field
    path.write_text(json.dumps(saved))
    with pytest.raises(TrainError, match=r"\(interp_fraction; .*--set net.interp_fraction=0.0"):
        train(debug_config("cigan", block_wall, run, epochs=2,
                           net={"interp_fraction": 0.5}), progress=False)
    again = train(debug_config("cigan", block_wall, run, epochs=2), progress=False)
    assert again.resumed_from_epoch == 1
