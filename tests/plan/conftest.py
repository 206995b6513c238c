"""Plan fixtures: the session's debug models (see ``plan_kit.py``), torch on one thread."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from plan_kit import Kit, one_thread, trained_models


@pytest.fixture(scope="session")
def kit(tmp_path_factory: pytest.TempPathFactory) -> Kit:
    """Dataset and debug-preset cigan/inverse/classifier runs (trained once per session)."""
    return trained_models(tmp_path_factory.getbasetemp())


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    with one_thread():
        yield
