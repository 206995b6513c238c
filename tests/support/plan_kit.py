"""Debug-preset models trained once per test session on a tiny recorded block-wall dataset.

Shared by ``tests/plan`` and ``tests/act`` (both conftests call :func:`trained_models`); the
session's base temp folder holds the runs, so the second caller reuses the first's.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from vpa.models.cigan import CIGAN
from vpa.models.classifier import TransitionClassifier
from vpa.train.checkpoint import load_model

REPO = Path(__file__).resolve().parents[2]
DOMAIN = "block-wall"


@dataclass(frozen=True)
class Kit:
    """The dataset and the three run directories."""

    dataset: Path
    cigan: Path
    inverse: Path
    classifier: Path

    def load_cigan(self) -> CIGAN:
        """The trained CIGAN (eval mode)."""
        model = load_model(self.cigan)
        if not isinstance(model, CIGAN):
            raise TypeError(f"{self.cigan}: not a CIGAN")
        return model

    def load_classifier(self) -> TransitionClassifier:
        """The trained transition classifier (eval mode)."""
        model = load_model(self.classifier)
        if not isinstance(model, TransitionClassifier):
            raise TypeError(f"{self.classifier}: not a classifier")
        return model


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """torch on one thread: the machine is shared and tiny models gain nothing from two."""
    saved = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(saved)


def trained_models(base: Path) -> Kit:
    """Record 6 labelled + 4 observation block-wall episodes and train debug models (once)."""
    from vpa.record.recorder import record
    from vpa.record.spec import load_spec
    from vpa.train import resolve, train

    root = base / "plan-kit"
    kit = Kit(root / "bw", root / "cigan", root / "inverse", root / "classifier")
    if (root / "done").is_file():
        return kit
    root.mkdir(parents=True, exist_ok=True)
    record(load_spec(REPO / "recorders/block-wall-random-poke.toml").with_overrides(episodes=6),
           kit.dataset, progress=False)
    record(load_spec(REPO / "recorders/block-wall-human.toml").with_overrides(episodes=4),
           kit.dataset, progress=False)
    with one_thread():
        for name, out in (("cigan", kit.cigan), ("inverse", kit.inverse),
                          ("classifier", kit.classifier)):
            train(resolve(name, str(kit.dataset), str(out), preset="debug", epochs=1),
                  progress=False)
    (root / "done").write_text("ok\n")
    return kit


def scene_images(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                         np.ndarray]:
    """A block-wall start image, goal image, context, start state and goal state."""
    from vpa.sim import make_env

    with make_env(DOMAIN) as env:
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        a, b = env.sample_state(rng), env.sample_state(rng)
        env.set_state(b)
        goal = env.observe()
        env.set_state(a)
        context = env.context()
        if context is None:
            raise TypeError("block-wall has a context image")
        return env.observe(), goal, context, a, b
