"""Act fixtures: the same session models as ``tests/plan`` (its ``plan_kit.py``)."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "plan"))  # plan_kit, when run alone

from plan_kit import Kit, one_thread, trained_models


@pytest.fixture(scope="session")
def kit(tmp_path_factory: pytest.TempPathFactory) -> Kit:
    """Dataset and debug-preset cigan/inverse/classifier runs (trained once per session)."""
    return trained_models(tmp_path_factory.getbasetemp())


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    with one_thread():
        yield
