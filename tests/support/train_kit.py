"""Helpers of the training tests (a module of its own name: `conftest` is ambiguous when
several test folders are collected together)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from vpa.record.recorder import record
from vpa.record.spec import load_spec
from vpa.train import TrainConfig, resolve

RECORDERS = Path(__file__).resolve().parents[2] / "recorders"


def record_into(folder: Path, spec_name: str, *, episodes: int, steps: int,
                **env_params: Any) -> None:
    """Record ``episodes`` more episodes of ``steps`` transitions with
    ``recorders/<spec_name>`` (after those the folder holds)."""
    spec = load_spec(RECORDERS / f"{spec_name}.toml").with_overrides(episodes=episodes)
    spec = dataclasses.replace(spec, steps_per_episode=steps,
                               env_params={**spec.env_params, **env_params})
    record(spec, folder, workers=1, progress=False, add=True)


def debug_config(model: str, dataset: Path, out: Path, **overrides: Any) -> TrainConfig:
    """The ``debug`` preset job of ``model`` on ``dataset`` (one thread, seconds to run)."""
    return resolve(model, str(dataset), str(out), "debug", **{"threads": 1, **overrides})


def synthetic(factory: Any, folder: Path, streams: dict[str, int], *, steps: int = 6,
              domain: str = "block-wall") -> Path:
    """A dataset of ``make_episode`` episodes (64 x 64 x 3): stream -> episode count."""
    folder.mkdir(parents=True, exist_ok=True)
    for stream, count in streams.items():
        for seed in range(count):
            factory(folder, stream=stream, steps=steps, domain=domain, size=64, seed=seed)
    return folder


DOMAIN_HEADS: dict[str, dict[str, Any]] = {
    "rope": {"channels": 1, "head_dims": (2, 2), "n_choices": 0},
    "block_wall": {"channels": 3, "head_dims": (2,), "n_choices": 0},
    "two_block": {"channels": 3, "head_dims": (2,), "n_choices": 2},
}
"""Inverse-model action layouts of the simulated domains, to pass beside an action range, e.g.
``make_model("inverse", "debug", **DOMAIN_HEADS["two_block"], action_low=..., action_high=...)``
(training reads them from the dataset)."""
