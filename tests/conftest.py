"""Shared fixtures: an empty dataset folder and a factory of tiny synthetic episodes.

    def test_something(tmp_dataset, make_episode):
        path = make_episode(tmp_dataset, stream="labelled", steps=5)
        frame = make_episode.frame(step=2)          # the pixels written at step 2

Everything the factory writes is a pure function of its arguments (no clock, no randomness),
so a test can recompute what it expects with ``make_episode.frame/action/state``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vpa.constants import (
    STREAM_EXECUTION,
    STREAM_LABELLED,
    TOPIC_CONTEXT,
    TOPIC_GOAL_IMAGE,
    TOPIC_PLAN_IMAGE,
)
from vpa.log import EpisodeFacts, EpisodeWriter

pytest_plugins = ["support.fixtures",  # the trained debug kits, shared by several folders
                  "support.ray_kit",  # the local Ray instance of the `ray` tests
                  "support.s3_kit"]  # the local S3 server of the `s3` tests

T0_NS = 1_700_000_000_000_000_000  # log time of step 0
STEP_NS = 100_000_000  # 10 Hz
SPEC_TEXT = 'name = "synthetic"\n[source]\nkind = "test"\n'
ACTION_NAMES = ("dx_m", "dy_m")
STATE_NAMES = ("x_m", "y_m", "z_m")


class EpisodeFactory:
    """Writes one synthetic episode through :class:`EpisodeWriter` per call.

    Streams: ``labelled`` has images, actions (one fewer than frames) and states;
    ``observation`` has images only; ``execution`` has everything: images, actions, states, a
    context and a goal image at step 0, one plan image + latent per step, two plan scores,
    ``reset``/``success`` events.
    """

    @staticmethod
    def frame(step: int, size: int = 16, channels: int = 3, seed: int = 0) -> np.ndarray:
        """The uint8 (size, size, channels) image written at ``step``."""
        y, x, c = np.meshgrid(np.arange(size), np.arange(size), np.arange(channels),
                              indexing="ij")
        return ((step * 37 + y * 11 + x * 3 + c * 101 + seed * 7) % 256).astype(np.uint8)

    @staticmethod
    def action(step: int) -> np.ndarray:
        """The action written at ``step``."""
        return np.array([0.01 * step, -0.02 * step])

    @staticmethod
    def state(step: int, seed: int = 0) -> np.ndarray:
        """The state written at ``step``."""
        return np.array([0.1 * step, 0.2 * step + seed, -1.5])

    def __call__(self, folder: str | Path, *, stream: str = STREAM_LABELLED, steps: int = 4,
                 episode_id: str | None = None, domain: str = "two-block", size: int = 16,
                 channels: int = 3, seed: int = 0, spec_text: str | None = SPEC_TEXT,
                 flush_every: int = 8, compression: str = "lz4",
                 finish: bool = True) -> Path:
        """Write the episode; returns ``<id>.mcap`` (or ``<id>.mcap.partial`` when
        ``finish=False``: everything is written and flushed, then the writer is aborted)."""
        eid = episode_id or f"{stream}-{domain}-s{seed}-n{steps}"
        has_actions = stream in (STREAM_LABELLED, STREAM_EXECUTION)
        has_state = stream in (STREAM_LABELLED, STREAM_EXECUTION)
        facts = EpisodeFacts(
            episode_id=eid, stream=stream, domain=domain, source="sim", spec_name="synthetic",
            seed=seed, env_params={"size": size},
            action_names=ACTION_NAMES if has_actions else (),
            state_names=STATE_NAMES if has_state else (),
            image_shape=(size, size, channels), created_ns=T0_NS)
        writer = EpisodeWriter(folder, facts, spec_text=spec_text, flush_every=flush_every,
                               compression=compression).open()
        for t in range(steps):
            now = T0_NS + t * STEP_NS
            if t == 0 and stream == STREAM_EXECUTION:
                writer.event(0, "reset", {"seed": seed}, log_time_ns=now)
                writer.image(0, self.frame(900, size, channels), TOPIC_CONTEXT, log_time_ns=now)
                writer.image(0, self.frame(999, size, channels), TOPIC_GOAL_IMAGE,
                             log_time_ns=now)
                writer.plan_score(0, 0, "feasibility", 0.5, log_time_ns=now)
                writer.plan_score(0, 0, "distance", 2.25, log_time_ns=now)
            writer.image(t, self.frame(t, size, channels, seed), log_time_ns=now)
            if has_state:
                writer.state(t, self.state(t, seed), log_time_ns=now)
            if has_actions and t < steps - 1:
                writer.action(t, self.action(t), log_time_ns=now)
            if stream == STREAM_EXECUTION:
                writer.image(t, self.frame(500 + t, size, channels), TOPIC_PLAN_IMAGE,
                             log_time_ns=now)
                writer.plan_latent(t, 0, t, np.full(4, t, dtype=np.float32), log_time_ns=now)
                if t == steps - 1:
                    writer.event(t, "success", {"distance": 0.1}, log_time_ns=now)
        if finish:
            return writer.finish()
        return writer.abort()


@pytest.fixture
def tmp_dataset(tmp_path: Path) -> Path:
    """An empty dataset folder."""
    folder = tmp_path / "dataset"
    folder.mkdir()
    return folder


@pytest.fixture
def make_episode() -> EpisodeFactory:
    """The synthetic episode factory (see :class:`EpisodeFactory`)."""
    return EpisodeFactory()
