"""The training job's config: one frozen dataclass, every field documented.

Resolved from a preset (``debug``, ``small``, ``paper``) plus explicit settings (``--set
a.b=VALUE`` on the command line); unknown keys are errors. The model's own config fields are
the nested ``net`` table (``net.z_dim=0``), checked against that model's config. The resolved
config is saved as ``config.json`` in the run directory.
"""

from __future__ import annotations

import dataclasses
import enum
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import cache
from typing import Any

from vpa.config import Config, Device, Preset, bounded, field_types
from vpa.errors import SpecError


class ModelKind(enum.StrEnum):
    """What a training job trains."""

    CIGAN = "cigan"
    INVERSE = "inverse"
    CLASSIFIER = "classifier"
    VAE = "vae"
    TRACKER = "tracker"
    """The plan tracker: the inverse model trained on a CIGAN's image pairs."""

    @property
    def registry_name(self) -> str:
        """The model it builds (:mod:`vpa.models.registry`): a tracker is an inverse model."""
        return "inverse" if self is ModelKind.TRACKER else self.value


class CiganImages(enum.StrEnum):
    """What an inverse model trained with ``cigan_model`` sees as the CIGAN's images."""

    TARGET = "target"
    BOTH = "both"


class Symmetry(enum.StrEnum):
    """The inverse model's augmentation (:mod:`vpa.train.symmetries`)."""

    NONE = "none"
    D4 = "d4"
    DOMAIN = "domain"
    """The dataset's domain profile's (:attr:`vpa.domains.DomainProfile.symmetries`)."""


class NetFields(Config):
    """Base of the ``net`` tables: some of one model's config fields (the others unset)."""

    def to_dict(self) -> dict[str, Any]:
        """The fields that are set (unset ones are None and left out)."""
        return {k: v for k, v in super().to_dict().items() if v is not None}


@dataclass(frozen=True)
class _NoFields(NetFields):
    """No model fields set."""


@cache
def net_fields(model: str) -> type[NetFields]:
    """The ``net`` table of ``model``: each field of its config, optional (unset: None),
    with the same bounds and help.

    Raises:
        SpecError: not a model kind.
    """
    from vpa.models.registry import entry

    kind = ModelKind(model) if model in set(ModelKind) else None
    if kind is None:
        raise SpecError(f"train config: model {model!r} is not one of "
                        f"{', '.join(m.value for m in ModelKind)}")
    cls = entry(kind.registry_name).config
    hints = field_types(cls)
    specs = [(f.name, typing.Optional[hints[f.name]],  # noqa: UP045 - a runtime type
              dataclasses.field(default=None, metadata=f.metadata))
             for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    made = dataclasses.make_dataclass(f"{cls.__name__}Fields", specs, bases=(NetFields,),
                                      frozen=True)
    made.__doc__ = cls.__doc__
    made.__module__ = __name__
    return made


@dataclass(frozen=True)
class TrainConfig(Config):
    """One training job.

    Attributes:
        model: what to train: ``cigan``, ``inverse``, ``classifier``, ``vae``, or
            ``tracker`` (the plan tracker: the inverse model on the CIGAN's image pairs,
            ``cigan_images=both``, with the domain's symmetries; needs ``cigan_model``).
        dataset: dataset folder (indexed with ``vpa build``; built on demand).
        out: run directory (created; an existing run is resumed, never overwritten).
        preset: model preset and training schedule (``debug``, ``small``, ``paper``).
        epochs: passes over the training split.
        batch_size: samples per optimisation step.
        lr: Adam learning rate (every optimiser of the job).
        beta1: Adam beta1 (0.5 for the GAN, as in DCGAN/CIGAN).
        beta2: Adam beta2.
        seed: seeds model init, data order and every random draw of the job.
        val_fraction: share of episodes held out for validation.
        max_steps_per_epoch: cap on steps per epoch (0: the whole split).
        checkpoint_every: save a checkpoint every this many epochs (and at the end).
        device: ``cpu``, ``cuda`` or ``auto``.
        threads: torch CPU threads (0: torch's default).
        cigan_model: for the classifier: a CIGAN run whose generated pairs serve as negatives;
            for the inverse model and the tracker: one whose images of the targets replace
            half of them.
        cigan_images: inverse model with ``cigan_model``: ``target`` (only o′ becomes the
            CIGAN's image) or ``both`` (o and o′ both do, with one z per row: the pair the
            tracker sees with ``reconstruct_observation``).
        symmetries: inverse model: ``none``, ``d4`` to turn or mirror each training pair (and
            its action) by one of the square's eight symmetries (ours;
            :mod:`vpa.train.symmetries`), or ``domain``: the dataset's domain profile's
            (``d4`` for the block domains).
        net: the model's own config fields over its preset (e.g. ``net.z_dim=0``); channels,
            action range and context come from the dataset and the domain's profile unless
            set here.
    """

    model: ModelKind
    dataset: str
    out: str
    preset: Preset = Preset.SMALL  # type: ignore[assignment]  # the field, not Config.preset
    epochs: int = bounded(20, ge=1)
    batch_size: int = bounded(64, ge=1)
    lr: float = bounded(2e-4, gt=0.0)
    beta1: float = bounded(0.5, ge=0.0, lt=1.0)
    beta2: float = bounded(0.999, ge=0.0, lt=1.0)
    seed: int = bounded(0, ge=0)
    val_fraction: float = bounded(0.1, ge=0.0, lt=1.0)
    max_steps_per_epoch: int = bounded(0, ge=0)
    checkpoint_every: int = bounded(1, ge=1)
    device: Device = Device.CPU
    threads: int = bounded(0, ge=0)
    cigan_model: str = ""
    cigan_images: CiganImages = CiganImages.TARGET
    symmetries: Symmetry = Symmetry.NONE
    net: NetFields = field(default_factory=_NoFields)

    @classmethod
    def field_config(cls, name: str, data: Mapping[str, Any]) -> type[Config] | None:
        """``net`` is the table of ``data["model"]``'s config fields."""
        if name == "net":
            model = data.get("model")
            model = model.value if isinstance(model, enum.Enum) else model
            return net_fields(str(model)) if model in set(ModelKind) else _NoFields
        return super().field_config(name, data)

    def problems(self) -> list[str]:
        """Settings that do not go together."""
        found = []
        inverse = self.model in (ModelKind.INVERSE, ModelKind.TRACKER)
        if self.symmetries is not Symmetry.NONE and not inverse:
            found.append(f"symmetries {self.symmetries.value!r} is for the inverse model "
                         "(vpa train inverse DATA --symmetries d4)")
        if (self.cigan_images is not CiganImages.TARGET and self.model is not ModelKind.TRACKER
                and (not inverse or not self.cigan_model)):
            found.append(f"cigan_images {self.cigan_images.value!r} is for the inverse model "
                         "with a CIGAN run: vpa train inverse DATA --cigan CIGAN_RUN "
                         "--cigan-images both")
        if self.model is ModelKind.TRACKER and not self.cigan_model:
            found.append("the tracker learns from a CIGAN's images: vpa train tracker DATA "
                         "--cigan CIGAN_RUN")
        if self.cigan_model and self.model not in (ModelKind.CLASSIFIER, ModelKind.INVERSE,
                                                   ModelKind.TRACKER):
            found.append(f"--cigan is for the classifier (generated negatives), the inverse "
                         f"model and the tracker (imagined targets), not for "
                         f"{self.model.value!r}; drop it")
        want = self.field_config("net", {"model": self.model})
        if not isinstance(self.net, want or NetFields) and self.net.to_dict():
            found.append(f"net holds {type(self.net).__name__}, not {self.model.value}'s fields")
        return found

    @property
    def registry_name(self) -> str:
        """The model it builds (a tracker is an inverse model)."""
        return self.model.registry_name


# Training schedules per preset (the model sizes live with each model's PRESETS).
SCHEDULES: dict[str, dict[str, Any]] = {
    "debug": {"epochs": 2, "batch_size": 8, "max_steps_per_epoch": 3},
    "small": {"epochs": 20, "batch_size": 64},
    "paper": {"epochs": 100, "batch_size": 64, "device": "auto"},
}

# Per model, on top of the preset's schedule: key "*" for every preset, else a preset name.
# The GAN keeps DCGAN's Adam (2e-4, beta1 0.5); the regressions train faster with the usual
# (1e-3, beta1 0.9): at DCGAN's the inverse model stayed at the mean action for 1000 steps
# (docs/findings.md, "Adam for the regressions").
_INVERSE_SCHEDULE: dict[str, dict[str, Any]] = {
    "*": {"lr": 1e-3, "beta1": 0.9},
    # 1.8k labelled pairs: batch 32 for more updates; ~2 min on one thread
    "small": {"batch_size": 32, "epochs": 30}}
MODEL_SCHEDULES: dict[str, dict[str, dict[str, Any]]] = {
    "inverse": _INVERSE_SCHEDULE,
    # the tracker is an inverse model on the CIGAN's image pairs, with the domain's symmetries
    "tracker": {**_INVERSE_SCHEDULE,
                "*": {**_INVERSE_SCHEDULE["*"], "cigan_images": "both",
                      "symmetries": "domain"}},
}


def schedule(model: str, preset: str) -> dict[str, Any]:
    """The schedule fields of ``model`` at ``preset`` (preset, then the model's own)."""
    out = dict(SCHEDULES.get(preset, {}))
    per_model = MODEL_SCHEDULES.get(model, {})
    out.update(per_model.get("*", {}))
    out.update(per_model.get(preset, {}))
    return out


def resolve(model: str, dataset: str, out: str, preset: str = "small",
            sets: Iterable[str] = (), **overrides: Any) -> TrainConfig:
    """The config of a job: the preset's schedule, the model's own schedule on top
    (``MODEL_SCHEDULES``), then ``overrides`` (None values skipped), then ``sets``
    (``a.b=VALUE`` items, as ``vpa train --set``).

    Raises:
        SpecError: unknown model, preset or key, or an invalid value.
    """
    if preset not in SCHEDULES:
        raise SpecError(f"train config: preset {preset!r} is not one of "
                        f"{', '.join(sorted(SCHEDULES))}")
    values: dict[str, Any] = {"model": model, "dataset": dataset, "out": out, "preset": preset}
    values.update(schedule(model, preset))
    values.update({k: v for k, v in overrides.items() if v is not None})
    return TrainConfig.from_dict(values).override(sets)
