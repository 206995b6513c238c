"""One trainer, one job per model, checkpoints with provenance."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from vpa.train.config import TrainConfig, resolve

if TYPE_CHECKING:
    from vpa.train.trainer import Result, train

__all__ = ["Result", "TrainConfig", "resolve", "train"]


def __getattr__(name: str) -> Any:
    # Lazy (PEP 562): the `vpa` command reads TrainConfig for its flags at start; the trainer
    # (torch) loads when a job runs.
    if name in ("Result", "train"):
        from vpa.train import trainer

        return getattr(trainer, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
