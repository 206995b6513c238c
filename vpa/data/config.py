"""How a dataset index is built: :class:`BuildConfig` (no pyarrow, so that the command line
can read its fields and defaults before anything heavy is imported)."""

from __future__ import annotations

from dataclasses import dataclass

from vpa.config import Config, bounded


@dataclass(frozen=True)
class BuildConfig(Config):
    """How an index is built (``vpa build --seed``, ``--val-fraction``, ``--set KEY=VALUE``).

    Attributes:
        seed: seed of the train/val split.
        val_fraction: fraction of each stream's episodes held out in ``val`` (at least one
            when a stream has two or more episodes and the fraction is > 0).
    """

    seed: int = 0
    val_fraction: float = bounded(0.1, ge=0.0, lt=1.0)
