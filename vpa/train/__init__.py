"""One trainer, one job per model, checkpoints with provenance."""

from vpa.train.config import TrainConfig, resolve
from vpa.train.trainer import Result, train

__all__ = ["Result", "TrainConfig", "resolve", "train"]
