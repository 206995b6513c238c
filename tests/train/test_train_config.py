"""The job config: presets and per-model schedules resolve, round-trip, and reject bad keys."""

from __future__ import annotations

import json

import pytest

from vpa.errors import SpecError
from vpa.train import TrainConfig, resolve
from vpa.train.config import SCHEDULES
from vpa.train.jobs import JOBS


@pytest.mark.parametrize("preset", sorted(SCHEDULES))
@pytest.mark.parametrize("model", sorted(JOBS))
def test_every_model_and_preset_round_trips(model: str, preset: str) -> None:
    cigan = "runs/c" if model == "tracker" else None
    cfg = resolve(model, "datasets/x", "runs/x", preset, net={"width": 4}, seed=7,
                  cigan_model=cigan)
    assert (cfg.model, cfg.preset, cfg.seed) == (model, preset, 7)
    assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_model_schedule_on_top_of_the_preset_and_overrides_on_top_of_both() -> None:
    gan = resolve("cigan", "d", "r", "small")
    inv = resolve("inverse", "d", "r", "small")
    assert (gan.lr, gan.beta1, gan.batch_size) == (2e-4, 0.5, 64)  # DCGAN's Adam
    assert (inv.lr, inv.beta1, inv.batch_size) == (1e-3, 0.9, 32)
    assert resolve("inverse", "d", "r", "debug").batch_size == 8  # debug stays tiny
    assert resolve("inverse", "d", "r", "small", lr=5e-4, batch_size=None).lr == 5e-4
    assert resolve("inverse", "d", "r", "small", batch_size=None).batch_size == 32


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"preset": "huge"}, "preset 'huge' is not one of"),
    ({"epochs": 0}, "epochs must be >= 1, got 0"),
    ({"val_fraction": 1.0}, r"val_fraction must be < 1, got 1.0"),
    ({"device": "tpu"}, "device 'tpu'"),
    ({"learning_rate": 1.0}, r"unknown key\(s\) 'learning_rate'; valid keys here: model,"),
    ({"lr": float("nan")}, r"^train config: lr must be a finite number, got nan$"),
    ({"threads": -2}, r"^train config: threads must be >= 0, got -2$"),
    ({"symmetries": "d4"}, r"symmetries 'd4' is for the inverse model"),
])
def test_bad_config_is_a_spec_error(kwargs: dict, match: str) -> None:
    with pytest.raises(SpecError, match=match):
        resolve("vae", "d", "r", **kwargs)


def test_every_problem_is_reported_at_once() -> None:
    with pytest.raises(SpecError, match=r"epochs must be >= 1.*batch_size must be >= 1.*lr "):
        TrainConfig(model="vae", dataset="d", out="r", epochs=0, batch_size=0, lr=-1.0)
