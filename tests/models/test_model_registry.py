"""Registry and configs: every name and preset builds, configs round-trip, bad keys fail."""

from __future__ import annotations

import json

import pytest
import torch
from support.train_kit import DOMAIN_HEADS

from vpa.errors import ModelError, SpecError
from vpa.models import cigan, classifier, inverse, qnet, vae
from vpa.models.registry import MODEL_NAMES, REGISTRY, build_model, make_config, make_model

CLASSES = {
    "cigan": cigan.CIGAN,
    "inverse": inverse.InverseModel,
    "classifier": classifier.TransitionClassifier,
    "vae": vae.VAE,
    "qnet": qnet.QNetwork,
}


def test_model_names() -> None:
    assert MODEL_NAMES == ("cigan", "inverse", "classifier", "vae", "qnet")
    assert set(REGISTRY) == set(CLASSES)


@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("preset", ["debug", "small"])
def test_make_model_every_name_and_preset(name: str, preset: str) -> None:
    model = make_model(name, preset)
    assert isinstance(model, CLASSES[name])
    assert model.config == REGISTRY[name].config.preset(preset)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_presets_grow(name: str) -> None:
    sizes = [sum(p.numel() for p in make_model(name, p).parameters()) for p in ("debug", "small")]
    assert sizes[0] < sizes[1]
    assert set(REGISTRY[name].config.PRESET_TABLE) >= {"debug", "small", "paper"}


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_config_json_round_trip(name: str) -> None:
    config = make_config(name, "small")
    text = json.dumps(config.to_dict())
    again = REGISTRY[name].config.from_dict(json.loads(text))
    assert again == config
    assert hash(again) == hash(config)  # lists came back as tuples
    rebuilt = build_model(name, json.loads(text))
    assert rebuilt.config == config


def test_unknown_name_preset_and_key_are_named() -> None:
    with pytest.raises(ModelError, match=r"unknown model 'gan'; models are \['cigan', 'inverse'"):
        make_model("gan", "small")
    with pytest.raises(SpecError,
                       match=r"vae config: unknown preset 'huge'; presets are debug, paper"):
        make_model("vae", "huge")
    with pytest.raises(
        SpecError, match=r"unknown key\(s\) 'latent'; valid keys here: channels, width, latent_dim"
    ):
        make_model("vae", "debug", latent=3)
    with pytest.raises(SpecError, match=r"vae config: unknown key\(s\) 'bogus'"):
        vae.VAEConfig.from_dict({"bogus": 1, "width": 4})
    with pytest.raises(SpecError, match=r"qnet config: unknown key\(s\) 'bogus'"):
        build_model("qnet", {"bogus": 1})


def test_overrides_apply_and_lists_become_tuples() -> None:
    model = make_model("inverse", "debug", **DOMAIN_HEADS["block_wall"],
                       action_low=[-0.05, -0.05], action_high=[0.05, 0.05])  # fmt: skip
    assert model.config.action_low == (-0.05, -0.05)
    assert model.config.channels == 3
    out = model(torch.zeros(2, 3, 64, 64), torch.zeros(2, 3, 64, 64))
    assert out.action.shape == (2, 2)


def test_invalid_values_all_reported() -> None:
    with pytest.raises(SpecError, match=r"width must be >= 1, got 0; beta must be >= 0, got -1"):
        make_config("vae", "debug", width=0, beta=-1.0)
    with pytest.raises(SpecError,
                       match=r"width must be an integer, got '8'; beta must be a number"):
        vae.VAEConfig.from_dict({"width": "8", "beta": True})
    with pytest.raises(SpecError, match=r"hidden\[1\] must be an integer, got 5.5"):
        build_model("qnet", {"hidden": [4, 5.5]})


def test_loss_roles() -> None:
    assert set(REGISTRY["cigan"].losses) == {"d", "g"}
    assert all(set(REGISTRY[n].losses) == {"main"} for n in MODEL_NAMES if n != "cigan")
