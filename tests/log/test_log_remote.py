"""Datasets on object storage, against a real S3 API server on 127.0.0.1 (moto)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from support.record_kit import content, our_stderr, run_vpa, tiny_spec_text
from support.train_kit import debug_config

from vpa.errors import LogWriteError
from vpa.log.reader import EpisodeReader
from vpa.log.remote import dataset_folder, open_dataset
from vpa.record.recorder import record
from vpa.record.spec import parse_spec

pytestmark = pytest.mark.s3


def _spec(**kw: Any) -> Any:
    return parse_spec(tiny_spec_text(**kw), name="tiny")


def _complete(bucket: Any, prefix: str, tmp: Path) -> list[str]:
    """Download every object under prefix; each must read as a finished episode."""
    names = bucket.keys(prefix)
    tmp.mkdir(exist_ok=True)
    for name in names:
        local = tmp / name
        bucket.fs.get_file(f"{bucket.name}/{prefix}/{name}", str(local))
        ep = EpisodeReader(local)  # refuses a partial or cut-short file
        assert ep.status == "complete" and not ep.truncated, name
    return names


def test_record_into_a_bucket_then_build_train_and_replay(s3_bucket: Any,
                                                          tmp_path: Path) -> None:
    uri = s3_bucket.uri("bw")
    spec = _spec(domain="block-wall", episodes=4, steps=12, seed=2)
    summary = record(spec, uri, progress=False)
    ids = [f"block-wall-labelled-s2-e{i:05d}" for i in range(4)]
    assert list(summary.episode_ids) == ids and summary.folder == uri
    assert s3_bucket.keys("bw") == [f"{i}.mcap" for i in ids]  # no partial, no index
    assert _complete(s3_bucket, "bw", tmp_path / "got") == [f"{i}.mcap" for i in ids]
    local = record(spec, tmp_path / "local", progress=False)
    for eid in ids:
        assert content(tmp_path / "got" / f"{eid}.mcap") == content(
            tmp_path / "local" / f"{eid}.mcap")
    # a rerun finds every episode there; --add records after them, here with a pool
    assert record(spec, uri, progress=False).episode_ids == ()
    more = record(spec.with_overrides(episodes=2), uri, progress=False, workers=2, add=True)
    assert more.episode_ids == ("block-wall-labelled-s2-e00004", "block-wall-labelled-s2-e00005")
    assert len(s3_bucket.keys("bw")) == 6
    # publishing never overwrites
    ds = open_dataset(uri)
    with pytest.raises(FileExistsError):
        ds.publish(tmp_path / "local" / f"{ids[0]}.mcap")
    with pytest.raises(LogWriteError, match=r"a partial recording is never published"):
        ds.publish(tmp_path / "x.mcap.partial")
    # build: the index goes into the local cache, never into the bucket
    built = run_vpa("build", uri, "--json")
    assert built.returncode == 0, our_stderr(built.stderr)
    cache = dataset_folder(uri)
    assert (cache / "index").is_dir() and cache != tmp_path / "local"
    assert len(s3_bucket.keys("bw")) == 6 and "index" not in s3_bucket.keys("bw")
    # train a few steps from the URI
    from vpa.train import train

    result = train(debug_config("inverse", uri, tmp_path / "run"),  # type: ignore[arg-type]
                   progress=False)
    assert result.steps > 0 and (tmp_path / "run" / "checkpoints" / "last.pt").is_file()
    assert f'"dataset": "{uri}"' in (tmp_path / "run" / "provenance.json").read_text()
    # replay from the URI
    rrd = tmp_path / "bw.rrd"
    shown = run_vpa("replay", uri, "--save", rrd, "--json", timeout=120)
    assert shown.returncode == 0, our_stderr(shown.stderr)
    assert rrd.stat().st_size > 0 and '"episodes"' in shown.stdout
    del local


def test_a_killed_recording_leaves_only_complete_episodes(s3_bucket: Any,
                                                          tmp_path: Path) -> None:
    spec_path = tmp_path / "slow.toml"
    spec_path.write_text(tiny_spec_text(domain="block-wall", episodes=6, steps=150, seed=4,
                                        flush_every=4))
    uri = s3_bucket.uri("killed")
    proc = subprocess.Popen([sys.executable, "-m", "vpa", "record", str(spec_path), "--out",
                             uri, "--no-progress"], env=s3_bucket.env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not s3_bucket.keys("killed"):
            time.sleep(0.05)
        assert s3_bucket.keys("killed"), "nothing was published"
        cache = Path(os.environ["VPA_CACHE"]) / "datasets"
        while time.monotonic() < deadline and not list(cache.glob("*/*.partial")):
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)  # mid-episode
    finally:
        proc.wait(timeout=30)
    names = _complete(s3_bucket, "killed", tmp_path / "got")
    assert 1 <= len(names) < 6 and all(n.endswith(".mcap") for n in names)
    assert list(cache.glob("*/*.partial")), "the episode in progress stays local"
    # a rerun finishes the missing episodes (as locally): the index held by the killed run's
    # partial is skipped and named (`vpa recover` publishes it), the others are recorded
    again = record(parse_spec(spec_path.read_text(), name="slow"), uri, progress=False)
    held = len(again.skipped_partials)
    assert again.present == len(names) and held <= 1
    assert again.episodes == 6 - len(names) - held
    assert len(_complete(s3_bucket, "killed", tmp_path / "again")) == 6 - held


def test_convert_bags_into_a_bucket(s3_bucket: Any, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    from support.datakit import IMAGE_TOPIC, make_bag

    from vpa.cli import main
    from vpa.ingest.convert_spec import ConvertSpec, TopicsSpec
    from vpa.ingest.rosbag import convert_rosbag

    bags = [str(make_bag(tmp_path / f"bag{i}", frames=3 + i).path) for i in range(2)]
    uri = s3_bucket.uri("rope")
    args = ["convert", "rosbag", *bags, "--image-topic", IMAGE_TOPIC, "--domain", "rope",
            "--name", "test", "--out", uri, "--json"]
    assert main(args) == 0
    spec = ConvertSpec(name="test", domain="rope", topics=TopicsSpec(image=IMAGE_TOPIC))
    local = convert_rosbag(bags, spec, tmp_path / "local")
    names = sorted(f"{e.episode_id}.mcap" for e in local.episodes)
    assert _complete(s3_bucket, "rope", tmp_path / "got") == names and len(names) == 2
    for name in names:
        assert (EpisodeReader(tmp_path / "got" / name).frames()[1].tobytes()
                == EpisodeReader(tmp_path / "local" / name).frames()[1].tobytes())
    from vpa.ingest.distributed import convert_rosbags_on
    from vpa.parallel import Serial

    again = convert_rosbags_on(Serial(), bags, spec, uri)
    assert (again.written, again.existing, again.out) == (0, 2, uri)
    capsys.readouterr()
    assert main(["convert", "video", "x.mp4", "--out", uri]) == 2
    assert "a video converts into a local folder" in capsys.readouterr().err


def test_a_uri_without_a_filesystem_is_one_error() -> None:
    from vpa.errors import DatasetError

    with pytest.raises(DatasetError, match=r"nosuch://x/y: no filesystem for this URI"):
        dataset_folder("nosuch://x/y")


def test_file_uris_are_local_folders(tmp_path: Path) -> None:
    assert dataset_folder(f"file://{tmp_path}") == tmp_path
    assert dataset_folder(tmp_path) == tmp_path


@pytest.mark.ray
def test_ray_records_into_a_bucket(s3_bucket: Any, tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="the ray extra: pip install -e '.[ray]'")
    spec_path = tmp_path / "tiny.toml"
    spec_path.write_text(tiny_spec_text(domain="block-wall", episodes=3, steps=6, seed=8))
    uri = s3_bucket.uri("on-ray")
    # its own local Ray instance, whose workers get this environment (the bucket's endpoint)
    run = subprocess.run([sys.executable, "-m", "vpa", "record", str(spec_path), "--out", uri,
                          "--ray", "--json"], env=s3_bucket.env, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, our_stderr(run.stderr)[-3000:]
    ids = [f"block-wall-labelled-s8-e{i:05d}" for i in range(3)]
    assert '"cluster": "local Ray instance 127.0.0.1:' in run.stdout
    assert _complete(s3_bucket, "on-ray", tmp_path / "got") == [f"{i}.mcap" for i in ids]
    local = record(parse_spec(spec_path.read_text(), name="tiny"), tmp_path / "local",
                   progress=False)
    for eid in local.episode_ids:
        assert content(tmp_path / "got" / f"{eid}.mcap") == content(
            tmp_path / "local" / f"{eid}.mcap")
