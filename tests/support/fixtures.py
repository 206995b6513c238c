"""Session fixtures of trained debug models, shared by the plan, act, evaluate and baseline
tests (registered in ``tests/conftest.py``)."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from support.evalkit import DomainKit, domain_kit
from support.plan_kit import Kit, one_thread, trained_models


@pytest.fixture(scope="session")
def kit(tmp_path_factory: pytest.TempPathFactory) -> Kit:
    """Dataset and debug-preset cigan/inverse/classifier runs (trained once per session)."""
    return trained_models(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="session")
def kits(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., DomainKit]:
    """``kits(domain, vae=False)``: a tiny dataset and debug runs of that domain (cached)."""
    base = tmp_path_factory.getbasetemp()

    def get(domain: str, vae: bool = False) -> DomainKit:
        with one_thread():
            return domain_kit(base, domain, vae=vae)

    return get


MODEL_TEST_DIRS = frozenset({"act", "baselines", "evaluate", "plan"})
"""Test folders whose tests run the trained kits."""


@pytest.fixture(autouse=True)
def _one_thread_for_models(request: pytest.FixtureRequest) -> Iterator[None]:
    """torch on one thread in the tests that run trained models (see :func:`one_thread`)."""
    if request.path.parent.name in MODEL_TEST_DIRS:
        with one_thread():
            yield
    else:
        yield
