"""Model registry: name -> config class, model class and loss functions.

Example:
    >>> model = make_model("cigan", "small", channels=1, z_dim=0)
    >>> saved = json.dumps(model.config.to_dict())  # beside the checkpoint
    >>> again = build_model("cigan", json.loads(saved))  # same architecture; load weights
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, Literal, overload

from torch import Tensor, nn

from vpa.config import Config
from vpa.errors import ModelError
from vpa.models import cigan, classifier, inverse, qnet, vae

LossFn = Callable[..., dict[str, Tensor]]


@dataclasses.dataclass(frozen=True)
class ModelEntry:
    """What the trainer needs to know about one model."""

    config: type[Config]
    """Its frozen config dataclass (``preset``, ``from_dict``, ``to_dict``)."""
    model: Callable[[Any], nn.Module]
    """Builds the model from a config."""
    losses: Mapping[str, LossFn]
    """Loss functions by role: ``main`` for one-optimiser models, ``d``/``g`` for the GAN."""


REGISTRY: dict[str, ModelEntry] = {
    "cigan": ModelEntry(cigan.CIGANConfig, cigan.CIGAN, {"d": cigan.d_loss, "g": cigan.g_loss}),
    "inverse": ModelEntry(inverse.InverseConfig, inverse.InverseModel, {"main": inverse.losses}),
    "classifier": ModelEntry(
        classifier.ClassifierConfig, classifier.TransitionClassifier, {"main": classifier.losses}
    ),
    "vae": ModelEntry(vae.VAEConfig, vae.VAE, {"main": vae.losses}),
    "qnet": ModelEntry(qnet.QNetConfig, qnet.QNetwork, {"main": qnet.losses}),
}
MODEL_NAMES: tuple[str, ...] = tuple(REGISTRY)


def entry(name: str) -> ModelEntry:
    """The registry entry of ``name``.

    Raises:
        ModelError: unknown name.
    """
    if name not in REGISTRY:
        raise ModelError(f"unknown model {name!r}; models are {list(MODEL_NAMES)!r}")
    return REGISTRY[name]


def make_config(name: str, preset: str, **overrides: Any) -> Config:
    """The config of model ``name`` at ``preset`` with ``overrides`` applied.

    Raises:
        ModelError: unknown name.
        SpecError: unknown preset or override key, or an invalid value.
    """
    return entry(name).config.preset(preset, **overrides)


@overload
def make_model(name: Literal["cigan"], preset: str, **overrides: Any) -> cigan.CIGAN: ...
@overload
def make_model(name: Literal["inverse"], preset: str, **overrides: Any) -> inverse.InverseModel: ...
@overload
def make_model(
    name: Literal["classifier"], preset: str, **overrides: Any
) -> classifier.TransitionClassifier: ...
@overload
def make_model(name: Literal["vae"], preset: str, **overrides: Any) -> vae.VAE: ...
@overload
def make_model(name: Literal["qnet"], preset: str, **overrides: Any) -> qnet.QNetwork: ...
@overload
def make_model(name: str, preset: str, **overrides: Any) -> nn.Module: ...
def make_model(name: str, preset: str, **overrides: Any) -> nn.Module:
    """Build model ``name`` from a preset (``debug``, ``small``, ``paper``) and overrides.

    Args:
        name: one of ``MODEL_NAMES``.
        preset: a preset of that model's config.
        **overrides: config field -> value (lists are taken as tuples).

    Returns:
        The model; its resolved config is ``model.config``.

    Raises:
        ModelError: unknown name, preset or override key, or an invalid value.
    """
    return entry(name).model(make_config(name, preset, **overrides))


def build_model(name: str, config: Mapping[str, Any]) -> nn.Module:
    """Rebuild model ``name`` from a saved config dict (``model.config.to_dict()``).

    Raises:
        ModelError: unknown name or config key, or an invalid value.
    """
    return entry(name).model(entry(name).config.from_dict(config))
