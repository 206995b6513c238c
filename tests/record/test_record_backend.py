"""Recording through an execution backend follows the local recorder's rule: the missing
episodes 0..N-1, or N more after the last with ``add``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from support.record_kit import content

from vpa.log.dataset import list_episodes
from vpa.parallel import make_backend
from vpa.record.recorder import record
from vpa.record.spec import RecorderSpec


def _ids(summary_ids: tuple[str, ...]) -> list[int]:
    return [int(e.rsplit("-e", 1)[1]) for e in summary_ids]


def test_backend_records_the_missing_episodes_then_adds(
        tmp_path: Path, tiny_spec: Callable[..., RecorderSpec]) -> None:
    spec = tiny_spec(domain="block-wall", episodes=3, steps=3, seed=4)
    local = record(spec, tmp_path / "local", progress=False)
    with make_backend(workers=1) as backend:
        first = record(spec, tmp_path / "b", progress=False, backend=backend)
        assert first.episode_ids == local.episode_ids
        for eid in first.episode_ids:
            assert content(tmp_path / "b" / f"{eid}.mcap") == content(
                tmp_path / "local" / f"{eid}.mcap")
        (tmp_path / "b" / f"{first.episode_ids[1]}.mcap").unlink()  # one lost episode
        again = record(spec.with_overrides(episodes=4), tmp_path / "b", progress=False,
                       backend=backend)
        assert _ids(again.episode_ids) == [1, 3] and again.present == 2
        more = record(spec.with_overrides(episodes=2), tmp_path / "b", progress=False,
                      backend=backend, add=True)
        assert _ids(more.episode_ids) == [4, 5]
    assert len(list_episodes(tmp_path / "b")) == 6
