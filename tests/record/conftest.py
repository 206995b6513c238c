"""Fixtures of the recorder tests: tiny recorder specs, built as TOML text.

    def test_x(spec_text, tmp_path):
        text = spec_text(domain="block-wall", policy="human", episodes=3, steps=4)
        spec = parse_spec(text, name="tiny")
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from support.record_kit import tiny_spec_text

from vpa.record.spec import RecorderSpec, parse_spec


@pytest.fixture
def spec_text() -> Callable[..., str]:
    """Builds the TOML text of a tiny spec (see :func:`tiny_spec_text`)."""
    return tiny_spec_text


@pytest.fixture
def write_spec(tmp_path: Path) -> Callable[..., Path]:
    """Writes a tiny spec file ``tmp_path/specs/<name>.toml``; returns its path."""
    def write(name: str = "tiny", **kwargs: object) -> Path:
        folder = tmp_path / "specs"
        folder.mkdir(exist_ok=True)
        path = folder / f"{name}.toml"
        path.write_text(tiny_spec_text(**kwargs))  # type: ignore[arg-type]
        return path
    return write


@pytest.fixture
def tiny_spec() -> Callable[..., RecorderSpec]:
    """Parses a tiny spec from keyword arguments of :func:`tiny_spec_text`."""
    def make(name: str = "tiny", **kwargs: object) -> RecorderSpec:
        return parse_spec(tiny_spec_text(**kwargs), name=name)  # type: ignore[arg-type]
    return make
