"""Fixtures of the trainer tests: tiny datasets, recorded by our recorders or synthetic.

    def test_x(block_wall, tmp_path):
        result = train(debug_config("inverse", block_wall, tmp_path / "run"), progress=False)

Recorded datasets (``block_wall``: labelled + observation episodes of the fixed wall;
``two_block``: labelled, with the which-block choice; ``walls``: block-wall with a new wall
placement per episode, so it has varying context images) are recorded once per session with
the specs of ``recorders/`` cut down to a few short episodes, and indexed. Tests must not
write into them; a test that needs a dataset of its own copies one or writes one with the
``make_episode`` factory (64 x 64 frames, see :func:`synthetic`).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from support.train_kit import debug_config, record_into, synthetic  # noqa: F401

from vpa.data.build import build_index


@pytest.fixture(autouse=True)
def one_thread() -> Iterator[None]:
    """One torch thread: tiny models run faster so, and other jobs share this machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def block_wall(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """block-wall, fixed wall: 5 labelled + 4 observation episodes of 12 transitions."""
    folder = tmp_path_factory.mktemp("block_wall")
    record_into(folder, "block-wall-random-poke", episodes=5, steps=12)
    record_into(folder, "block-wall-human", episodes=4, steps=12)
    build_index(folder)
    return folder


@pytest.fixture(scope="session")
def two_block(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """two-block: 4 labelled episodes of 10 transitions (actions: block, dx_m, dy_m)."""
    folder = tmp_path_factory.mktemp("two_block")
    record_into(folder, "two-block-random-poke", episodes=4, steps=10)
    build_index(folder)
    return folder


@pytest.fixture(scope="session")
def walls(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """block-wall with a random wall per episode: 4 observation episodes of 8 transitions."""
    folder = tmp_path_factory.mktemp("walls")
    record_into(folder, "block-wall-human", episodes=4, steps=8, wall="random")
    build_index(folder)
    return folder
