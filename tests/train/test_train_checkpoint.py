"""Checkpoints: save -> load_model -> the same outputs; data only, never code."""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import pytest
import torch
from support.train_kit import debug_config

from vpa.errors import ModelError
from vpa.models.common import NEXT_OBS, OBS
from vpa.train.batches import load_train_data
from vpa.train.checkpoint import CKPT_DIR, LAST, load, load_model, save
from vpa.train.jobs import make_job

MODELS = ("cigan", "inverse", "classifier", "vae")


def outputs(model: Any, name: str, batch: dict[str, torch.Tensor]) -> list[torch.Tensor]:
    """Everything a model computes, in eval mode (no dropout, BatchNorm running stats)."""
    model.eval()
    o, o2 = batch[OBS], batch[NEXT_OBS]
    g = torch.Generator().manual_seed(3)
    with torch.no_grad():
        if name == "cigan":
            s = model.sample_prior(o.shape[0], generator=g)
            s2 = model.sample_next(s, 1, generator=g)[:, 0]
            fake = model.generate(s, s2, context=batch.get("context") if model.config.context
                                  else None, generator=g)
            return [s2, *fake, model.encode_q(o), model.discriminate(o, o2)]
        if name == "inverse":
            out = model(o, o2)
            return [out.action, out.normalised]
        if name == "classifier":
            return [model(o, o2)]
        return [model.embed(o), model.decode(model.embed(o))]


@pytest.mark.parametrize("name", MODELS)
def test_save_load_identical_outputs(name: str, block_wall: Path, tmp_path: Path) -> None:
    torch.manual_seed(0)
    data = load_train_data(block_wall)
    job = make_job(debug_config(name, block_wall, tmp_path / "run"), data, torch.device("cpu"))
    opt = job.optimizers()
    batch = next(job.batches("train", 0))
    for _ in range(2):  # move BatchNorm statistics and spectral-norm vectors off their init
        job.step(batch, opt, 0, torch.Generator().manual_seed(0))
    path = tmp_path / "run" / CKPT_DIR / LAST
    save(path, model_name=name, model=job.model, optimizers=opt, epoch=0, step=2)
    want = outputs(job.model, name, batch)
    for source in (path, tmp_path / "run"):  # a checkpoint file or a run directory
        loaded = load_model(source)
        assert type(loaded) is type(job.model)
        assert loaded.config == job.model.config
        assert not loaded.training
        got = outputs(loaded, name, batch)
        assert all(torch.equal(a, b) for a, b in zip(want, got, strict=True))
    fresh = make_job(debug_config(name, block_wall, tmp_path / "other"), data,
                     torch.device("cpu")).model
    assert not all(torch.equal(a, b) for a, b in
                   zip(want, outputs(fresh, name, batch), strict=True))


def test_load_refuses_missing_and_foreign_files(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="no checkpoint; train first"):
        load_model(tmp_path)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ModelError, match=r"junk\.pt: not a readable vpa checkpoint \(its bytes "
                                         r"are not a torch checkpoint\)$"):
        load(junk)
    cut = tmp_path / "cut.pt"
    torch.save({"format": 1, "w": torch.zeros(64)}, cut)
    cut.write_bytes(cut.read_bytes()[:100])
    with pytest.raises(ModelError, match=r"cut short or corrupt: not a complete torch zip "
                                         r"archive; restore or retrain it\)$"):
        load(cut)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(ModelError, match="not a vpa checkpoint"):
        load_model(other)


class Payload:
    """A pickled object whose unpickling runs code: weights_only loading must refuse it."""

    def __reduce__(self) -> tuple:
        return (print, ("code ran",))


def test_load_never_unpickles_code(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "evil.pt"
    with open(path, "wb") as f:
        pickle.dump({"format": 1, "model": Payload()}, f, protocol=2)
    with pytest.raises(ModelError, match="not a readable vpa checkpoint") as info:
        load(path)
    assert "code ran" not in capsys.readouterr().out
    saved = tmp_path / "object.pt"
    torch.save({"format": 1, "model": Payload()}, saved)
    refused = r"it holds Python objects \(print\), not only tensors and plain values; vpa never"
    with pytest.raises(ModelError, match=refused) as info2:
        load(saved)
    for message in (str(info.value), str(info2.value)):  # one line of ours, not torch's advice
        assert "\n" not in message and "weights_only" not in message, message
