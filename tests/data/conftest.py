"""Fixtures of the data tests (the helpers are in ``datakit.py``)."""

from __future__ import annotations

from typing import Any

import pytest
from datakit import make_bag, write_video


@pytest.fixture(name="make_bag")
def make_bag_fixture() -> Any:
    """:func:`datakit.make_bag`."""
    return make_bag


@pytest.fixture(name="write_video")
def write_video_fixture() -> Any:
    """:func:`datakit.write_video`."""
    return write_video
