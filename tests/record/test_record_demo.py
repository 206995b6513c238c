"""``vpa demo``: a small block-wall dataset with both streams, reused on a second run."""

from __future__ import annotations

from pathlib import Path

from vpa.log.dataset import list_episodes
from vpa.log.reader import EpisodeReader
from vpa.record.demo_dataset import demo_dataset, demo_spec


def test_demo_records_both_streams_then_reuses_them(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    first = demo_dataset(out, labelled=3, observation=2, steps=5, progress=False)
    assert first.episodes == {"labelled": 3, "observation": 2}
    assert first.transitions == {"labelled": 15, "observation": 10}
    assert not first.reused and len(first.recorded) == 2
    files = list_episodes(out)
    assert len(files) == 5
    assert first.size_bytes == sum(p.stat().st_size for p in files)
    streams = sorted(EpisodeReader(p).facts.stream for p in files)
    assert streams == ["labelled"] * 3 + ["observation"] * 2
    for p in files:
        ep = EpisodeReader(p)
        assert ep.facts.domain == "block-wall" and ep.status == "complete"
        assert ep.facts.spec_sha256 == demo_spec(ep.facts.stream, 5).sha256
    mtimes = {p: p.stat().st_mtime_ns for p in files}

    again = demo_dataset(out, labelled=3, observation=2, steps=5, progress=False)
    assert again.reused and again.episodes == first.episodes
    assert {p: p.stat().st_mtime_ns for p in list_episodes(out)} == mtimes

    more = demo_dataset(out, labelled=4, observation=2, steps=5, progress=False)
    assert more.episodes == {"labelled": 4, "observation": 2}
    assert [r.episodes for r in more.recorded] == [1]
    assert len(list_episodes(out)) == 6
