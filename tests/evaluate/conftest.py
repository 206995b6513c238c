"""Evaluation fixtures: tiny trained models per domain (once per session), one torch thread."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))  # evalkit, when run alone

from evalkit import DomainKit, domain_kit, one_thread


@pytest.fixture(scope="session")
def kits(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., DomainKit]:
    """``kits(domain, vae=False)``: a tiny dataset and debug runs of that domain (cached)."""
    base = tmp_path_factory.getbasetemp()

    def get(domain: str, vae: bool = False) -> DomainKit:
        with one_thread():
            return domain_kit(base, domain, vae=vae)

    return get


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    with one_thread():
        yield
