"""Recorders under stress: two at once into one folder, and SIGKILL at random moments.

Whatever happens, a folder holds finished episodes that read completely (status complete),
``.partial`` files that recover, and nothing listed as data that is not complete.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from vpa.errors import LogReadError, LogWriteError
from vpa.log.dataset import list_episodes, list_partials
from vpa.log.reader import EpisodeReader
from vpa.log.recover import recover
from vpa.record.episode import parse_episode_id, record_episode
from vpa.record.policies import make_policy
from vpa.record.spec import check_env, load_spec

TRIALS = 24
STEPS = 6


def _popen(spec: Path, out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "vpa", "record", str(spec), "--out",
                             str(out), "--no-progress", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("add", [False, True])
def test_two_recorders_into_one_folder(tmp_path: Path, write_spec: Callable[..., Path],
                                       add: bool) -> None:
    """Two recorders of one spec share its 120 episodes; with --add each adds 120."""
    spec = write_spec(domain="block-wall", episodes=120, steps=4)
    out = tmp_path / "shared"
    extra = ["--add"] if add else []
    procs = [_popen(spec, out, "--json", *extra),
             _popen(spec, out, "--json", "--workers", "2", *extra)]
    summaries = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=120)
        assert p.returncode == 0, stderr
        summaries.append(json.loads(stdout))
    a, b = (set(s["episode_ids"]) for s in summaries)
    if add:
        assert len(a) == len(b) == 120
    assert not a & b  # no episode recorded twice
    finished = list_episodes(out)
    assert {p.name.removesuffix(".mcap") for p in finished} == a | b
    # Indices are dense: each recorder skipped what the other had claimed.
    indices = sorted(parse_episode_id(p.name.removesuffix(".mcap"))[3]  # type: ignore[index]
                     for p in finished)
    assert indices == list(range(240 if add else 120))
    assert list_partials(out) == []
    for path in finished[::17]:
        assert EpisodeReader(path).status == "complete"


def _clean_frames(spec_path: Path, index: int, folder: Path) -> np.ndarray:
    spec = load_spec(spec_path)
    env = check_env(spec)
    try:
        result = record_episode(env, make_policy(spec.policy), spec, folder, index)
    finally:
        env.close()
    assert result is not None
    return EpisodeReader(result.path).frames()[1]


def test_sigkill_at_random_moments(tmp_path: Path, write_spec: Callable[..., Path]) -> None:
    rng = random.Random(1234)
    specs = {"block-wall": write_spec("kill-bw", domain="block-wall", episodes=100_000,
                                      steps=STEPS, flush_every=2),
             "rope-static": write_spec("kill-rope", domain="rope-static", policy="human",
                                       episodes=100_000, steps=STEPS, flush_every=2)}
    outs = {d: tmp_path / d for d in specs}
    seen = {"finished": 0, "recovered": 0, "empty": 0, "leftover": 0}
    for trial in range(TRIALS):
        domain = "rope-static" if trial % 4 == 3 else "block-wall"
        out = outs[domain]
        before = set(os.listdir(out)) if out.is_dir() else set()
        proc = _popen(specs[domain], out, "--workers", "2" if trial % 6 == 5 else "1")
        # Kill at a random moment after recording began: once this run's first file is
        # there (start-up time varies with load, and the folder exists after the first run).
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and proc.poll() is None and not (
                out.is_dir() and set(os.listdir(out)) - before):
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.6))
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate()
        assert proc.returncode == -signal.SIGKILL
        if trial % 6 == 5:
            time.sleep(0.3)  # orphaned workers notice the parent is gone and stop
        # Everything listed as data is complete and whole.
        for path in list_episodes(out) if out.is_dir() else []:
            assert not path.name.endswith(".partial")
            ep = EpisodeReader(path)
            assert ep.status in ("complete", "recovered")
            if ep.status == "complete":
                assert ep.steps == STEPS + 1 and not ep.truncated
                assert ep.facts.episode_id == path.name.removesuffix(".mcap")
    clean = tmp_path / "clean"
    clean.mkdir()
    for domain, out in outs.items():
        assert out.is_dir()
        seen["finished"] += len(list_episodes(out))
        for partial in list_partials(out):
            ep_id = partial.name.removesuffix(".mcap.partial")
            try:
                episode = recover(partial)
            except LogReadError as exc:  # killed before its header or first frame reached disk
                assert "nothing is recoverable" in str(exc)
                assert partial.stat().st_size < 4096
                partial.unlink()
                seen["empty"] += 1
                continue
            except LogWriteError as exc:  # killed between publishing and removing it
                assert "a leftover" in str(exc)
                episode = recover(partial, force_remove_leftover=True)
                seen["leftover"] += 1
                assert EpisodeReader(episode).status == "complete"
                continue
            seen["recovered"] += 1
            ep = EpisodeReader(episode)
            assert ep.status == "recovered" and ep.facts.episode_id == ep_id
            frames = ep.frames()[1]
            # What was kept is exactly the start of the episode the seed describes.
            index = parse_episode_id(ep_id)[3]  # type: ignore[index]
            reference = _clean_frames(specs[domain], index, clean)
            assert len(frames) <= len(reference)
            np.testing.assert_array_equal(frames, reference[: len(frames)])
        assert list_partials(out) == []
        for path in list_episodes(out):
            assert EpisodeReader(path).status in ("complete", "recovered")
    assert seen["finished"] > 0 and seen["recovered"] > 0, seen
