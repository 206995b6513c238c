"""The training job's config: one frozen dataclass, every field documented.

Resolved from a preset (``debug``, ``small``, ``paper``) plus explicit overrides; unknown keys
are errors. The resolved config is saved as ``config.json`` in the run directory.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from vpa.config import known_fields
from vpa.errors import SpecError
from vpa.train.symmetries import SYMMETRIES


@dataclass(frozen=True)
class TrainConfig:
    """One training job.

    Attributes:
        model: model name (``cigan``, ``inverse``, ``classifier``, ``vae``).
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
        model_overrides: model config fields to replace (e.g. ``{"z_dim": 0}``); channels,
            action range and context are filled in from the dataset unless given here.
        cigan_model: for the classifier: a CIGAN run whose generated pairs serve as negatives;
            for the inverse model: one whose images of the targets replace half of them.
        cigan_images: inverse model with ``cigan_model``: ``target`` (only o′ becomes the
            CIGAN's image) or ``both`` (o and o′ both do, with one z per row: the pair the
            tracker sees with ``reconstruct_observation``).
        symmetries: inverse model: ``none``, or ``d4`` to turn or mirror each training pair
            (and its action) by one of the square's eight symmetries (ours;
            :mod:`vpa.train.symmetries`).
    """

    model: str
    dataset: str
    out: str
    preset: str = "small"
    epochs: int = 20
    batch_size: int = 64
    lr: float = 2e-4
    beta1: float = 0.5
    beta2: float = 0.999
    seed: int = 0
    val_fraction: float = 0.1
    max_steps_per_epoch: int = 0
    checkpoint_every: int = 1
    device: str = "cpu"
    threads: int = 0
    model_overrides: dict[str, Any] = field(default_factory=dict)
    cigan_model: str = ""
    cigan_images: str = "target"
    symmetries: str = "none"

    def __post_init__(self) -> None:
        problems = []
        if self.symmetries not in SYMMETRIES:
            problems.append(f"symmetries {self.symmetries!r} is not one of {SYMMETRIES}")
        elif self.symmetries != "none" and self.model != "inverse":
            problems.append(f"symmetries {self.symmetries!r} is for the inverse model "
                            "(vpa train inverse DATA --symmetries d4)")
        if self.cigan_images not in CIGAN_IMAGES:
            problems.append(f"cigan_images {self.cigan_images!r} is not one of {CIGAN_IMAGES}")
        elif self.cigan_images != "target" and (self.model != "inverse" or not self.cigan_model):
            problems.append(f"cigan_images {self.cigan_images!r} is for the inverse model with "
                            "a CIGAN run: vpa train inverse DATA --cigan CIGAN_RUN "
                            "--cigan-images both")
        if self.preset not in SCHEDULES:
            problems.append(f"preset {self.preset!r} is not one of {sorted(SCHEDULES)}")
        for name in ("epochs", "batch_size", "checkpoint_every"):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.val_fraction < 1.0:
            problems.append(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.device not in ("cpu", "cuda", "auto"):
            problems.append(f"device {self.device!r} is not one of ['auto', 'cpu', 'cuda']")
        if self.lr <= 0:
            problems.append(f"lr must be > 0, got {self.lr}")
        if problems:
            raise SpecError("train config: " + "; ".join(problems))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict of every field."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """Rebuild from ``to_dict()`` output; unknown keys raise SpecError."""
        return cls(**known_fields(cls, data, "train config"))


CIGAN_IMAGES = ("target", "both")
"""What an inverse model trained with ``cigan_model`` sees as the CIGAN's images."""

# Training schedules per preset (the model sizes live with each model's PRESETS).
SCHEDULES: dict[str, dict[str, Any]] = {
    "debug": {"epochs": 2, "batch_size": 8, "max_steps_per_epoch": 3},
    "small": {"epochs": 20, "batch_size": 64},
    "paper": {"epochs": 100, "batch_size": 64, "device": "auto"},
}

# Per model, on top of the preset's schedule: key "*" for every preset, else a preset name.
# The GAN keeps DCGAN's Adam (2e-4, beta1 0.5); the regressions train faster with the usual
# (1e-3, beta1 0.9). Measured on two-block, small preset, one CPU thread, 60 s each: the
# inverse model at (2e-4, 0.5) stayed at the mean action (RMSE 0.090 vs 0.089 for the mean)
# for 1000 steps; at (1e-3, 0.9) it reached 0.036. (See tools/bench_train.py and issue 5.)
MODEL_SCHEDULES: dict[str, dict[str, dict[str, Any]]] = {
    "inverse": {"*": {"lr": 1e-3, "beta1": 0.9},
                # 1.8k labelled pairs: batch 32 for more updates; ~2 min on one thread
                "small": {"batch_size": 32, "epochs": 30}},
}


def schedule(model: str, preset: str) -> dict[str, Any]:
    """The schedule fields of ``model`` at ``preset`` (preset, then the model's own)."""
    out = dict(SCHEDULES.get(preset, {}))
    per_model = MODEL_SCHEDULES.get(model, {})
    out.update(per_model.get("*", {}))
    out.update(per_model.get(preset, {}))
    return out


def resolve(model: str, dataset: str, out: str, preset: str = "small",
            **overrides: Any) -> TrainConfig:
    """The config of a job: the preset's schedule, the model's own schedule on top
    (``MODEL_SCHEDULES``), then ``overrides`` (None values skipped).

    Raises:
        SpecError: unknown preset or key, or an invalid value.
    """
    if preset not in SCHEDULES:
        raise SpecError(f"train config: preset {preset!r} is not one of {sorted(SCHEDULES)}")
    values: dict[str, Any] = {"model": model, "dataset": dataset, "out": out, "preset": preset}
    values.update(schedule(model, preset))
    values.update({k: v for k, v in overrides.items() if v is not None})
    return TrainConfig.from_dict(values)
