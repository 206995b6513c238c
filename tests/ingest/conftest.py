"""Fixtures of the ingest tests (the helpers are in ``support/datakit.py``)."""

from __future__ import annotations

from typing import Any

import pytest
from support.datakit import make_bag, write_video


@pytest.fixture(name="make_bag")
def make_bag_fixture() -> Any:
    """:func:`support.datakit.make_bag`."""
    return make_bag


@pytest.fixture(name="write_video")
def write_video_fixture() -> Any:
    """:func:`support.datakit.write_video`."""
    return write_video
