"""Bag conversion on a local Ray instance, one task per bag: the in-process episodes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from support.datakit import IMAGE_TOPIC, make_bag

from vpa.cli import main
from vpa.ingest.convert_spec import ConvertSpec, TopicsSpec
from vpa.ingest.distributed import convert_rosbags_on
from vpa.ingest.rosbag import convert_rosbag
from vpa.log.dataset import list_episodes
from vpa.log.reader import EpisodeReader

pytestmark = pytest.mark.ray


def test_ray_converts_what_this_process_converts(tmp_path: Path, ray_backend: Any,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    bags = [make_bag(tmp_path / f"bag{i}", frames=4 + i).path
            for i in range(3)]
    spec = ConvertSpec(name="test", domain="rope", topics=TopicsSpec(image=IMAGE_TOPIC))
    local = convert_rosbag(bags, spec, tmp_path / "local")
    on_ray = convert_rosbags_on(ray_backend, bags, spec, tmp_path / "ray")
    assert on_ray.to_dict() | {"out": ""} == local.to_dict() | {"out": ""}
    assert on_ray.written == 3 and on_ray.sources == [str(b) for b in bags]
    names = [p.name for p in list_episodes(tmp_path / "local")]
    assert [p.name for p in list_episodes(tmp_path / "ray")] == names
    for name in names:
        a, b = EpisodeReader(tmp_path / "ray" / name), EpisodeReader(tmp_path / "local" / name)
        assert a.frames()[1].tobytes() == b.frames()[1].tobytes()
        assert a.frames()[0].tolist() == b.frames()[0].tolist()
    # the command: every episode is there already, so nothing is written again
    code = main(["convert", "rosbag", *map(str, bags), "--image-topic", IMAGE_TOPIC,
                 "--domain", "rope", "--name", "test", "--out", str(tmp_path / "ray"),
                 "--ray", "--json"])
    shown = json.loads(capsys.readouterr().out)
    assert code == 0 and shown["written"] == 0 and shown["existing"] == 3
    assert shown["cluster"].startswith("local Ray instance 127.0.0.1:")
