"""Replay fixtures (the helpers live in ``support/replay_kit.py``)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def rrd_out(tmp_path: Path) -> Path:
    """Where a test saves its replay (the folder exists, the file does not)."""
    out = tmp_path / "out"
    out.mkdir()
    return out / "replay.rrd"
