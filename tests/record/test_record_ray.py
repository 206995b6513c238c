"""Recording on a local Ray instance: the local recorder's episodes, each exactly once."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from support.ray_kit import kill_worker_writing, wait_for
from support.record_kit import content

from vpa.log.dataset import list_episodes, list_partials
from vpa.record.recorder import RecordSummary, record
from vpa.record.spec import RecorderSpec

pytestmark = pytest.mark.ray


def test_ray_records_what_the_local_pool_records(
        tmp_path: Path, tiny_spec: Callable[..., RecorderSpec], ray_backend: Any) -> None:
    spec = tiny_spec(domain="block-wall", episodes=5, steps=4, seed=3)
    pool = record(spec, tmp_path / "pool", workers=2, progress=False)
    on_ray = record(spec, tmp_path / "ray", progress=False, backend=ray_backend)
    assert on_ray.episode_ids == pool.episode_ids and len(on_ray.episode_ids) == 5
    for eid in pool.episode_ids:
        assert content(tmp_path / "ray" / f"{eid}.mcap") == content(
            tmp_path / "pool" / f"{eid}.mcap")
    assert (on_ray.episodes, on_ray.transitions, on_ray.frames) == (5, 20, 25)
    assert on_ray.cluster.startswith("local Ray instance 127.0.0.1:")
    assert "on local Ray instance" in on_ray.lines()[1]
    # as locally: a rerun records nothing that is there; --add records after the last
    again = record(spec, tmp_path / "ray", progress=False, backend=ray_backend)
    assert again.episode_ids == () and again.present == 5
    more = record(spec.with_overrides(episodes=2), tmp_path / "ray", progress=False,
                  backend=ray_backend, add=True)
    assert more.episode_ids == ("block-wall-labelled-s3-e00005", "block-wall-labelled-s3-e00006")
    assert list_partials(tmp_path / "ray") == []


def test_a_killed_worker_leaves_every_episode_exactly_once(
        tmp_path: Path, tiny_spec: Callable[..., RecorderSpec], ray_backend: Any) -> None:
    spec = tiny_spec(domain="block-wall", episodes=4, steps=120, seed=5, flush_every=4)
    out = tmp_path / "ray"
    got: list[RecordSummary] = []
    failed: list[BaseException] = []

    def run() -> None:
        try:
            got.append(record(spec, out, progress=False, backend=ray_backend))
        except BaseException as exc:
            failed.append(exc)

    driver = threading.Thread(target=run)
    driver.start()
    partial = wait_for(out, "*.partial")  # an episode is being recorded
    kill_worker_writing(partial)
    driver.join(timeout=300)
    assert not failed, failed
    (summary,) = got
    ids = tuple(f"block-wall-labelled-s5-e{i:05d}" for i in range(4))
    assert summary.episode_ids == ids and summary.episodes == 4
    assert sorted(p.name for p in list_episodes(out)) == [f"{i}.mcap" for i in ids]
    assert list_partials(out) == []
    aside = sorted(p.name for p in (out / "aborted").iterdir())
    assert aside and all(name.endswith(".partial") for name in aside)  # kept, not data
    assert partial.name in aside
    # the retried episode holds what a local recording of it holds
    local = record(spec, tmp_path / "local", progress=False)
    assert local.episode_ids == ids
    for eid in ids:
        assert content(out / f"{eid}.mcap") == content(tmp_path / "local" / f"{eid}.mcap")
