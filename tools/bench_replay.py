"""Benchmark: episodes → ``.rrd``, our columnar replay against ``rr.log`` per frame.

    python tools/bench_replay.py [--episodes 10] [--frames 200] [--repeats 3] [--json out.json]

Writes a synthetic two-block dataset (64×64 RGB frames of blocks on a table, actions, states,
through :class:`vpa.log.EpisodeWriter`), then replays it to a ``.rrd`` two ways, in the same
process, alternating, each ``--repeats`` times:

- ``columns``: ``vpa.replay.replay`` — encoded PNG blobs sent as ``EncodedImage`` columns with
  ``send_columns``, scalars and arrows as columns, the blueprint;
- ``rr.log``: the naive way — for every frame decode the PNG, ``set_time`` and
  ``rr.log(rr.Image(...))``; the state, action and arrow of that step ``rr.log``-ged too.

Both read the episodes with the same reader and stop the clock once the file is flushed and
closed. Frames/s = observation frames / seconds (median over repeats). Prints a table and a
JSON object (also to ``--json``).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import rerun as rr

from vpa.constants import STREAM_LABELLED
from vpa.log import EpisodeFacts, EpisodeReader, EpisodeWriter
from vpa.log.dataset import list_episodes
from vpa.replay import ReplayConfig, replay
from vpa.replay import layout as L

TABLE_M = 1.5
SIZE = 64


def render(xy: np.ndarray) -> np.ndarray:
    """A 64×64 RGB top-down image: a grey table, two coloured blocks."""
    img = np.full((SIZE, SIZE, 3), 200, np.uint8)
    for (x, y), colour in zip(xy.reshape(2, 2), ((220, 40, 40), (40, 40, 220)), strict=True):
        u = int((x / TABLE_M + 0.5) * SIZE)
        v = int((0.5 - y / TABLE_M) * SIZE)
        cv2.rectangle(img, (u - 4, v - 4), (u + 4, v + 4), colour, -1)
    return img


def make_dataset(folder: Path, episodes: int, frames: int) -> int:
    """Write ``episodes`` labelled two-block episodes of ``frames`` frames; returns frames."""
    rng = np.random.default_rng(0)
    for e in range(episodes):
        facts = EpisodeFacts(
            episode_id=f"bench-{e:03d}", stream=STREAM_LABELLED, domain="two-block",
            source="sim", seed=e, env_params={"table_size_m": TABLE_M},
            action_names=("block", "dx_m", "dy_m"),
            state_names=("block0_x_m", "block0_y_m", "block1_x_m", "block1_y_m"),
            image_shape=(SIZE, SIZE, 3))
        xy = rng.uniform(-0.6, 0.6, size=4)
        with EpisodeWriter(folder, facts, flush_every=64) as ep:
            for t in range(frames):
                ep.image(t, render(xy))
                ep.state(t, xy)
                if t < frames - 1:
                    block = int(rng.integers(2))
                    d = rng.uniform(-0.05, 0.05, size=2)
                    ep.action(t, [block, *d])
                    xy[2 * block : 2 * block + 2] = np.clip(xy[2 * block : 2 * block + 2] + d,
                                                           -0.65, 0.65)
    return episodes * frames


def run_columns(folder: Path, out: Path) -> float:
    """Our path: ``vpa.replay``."""
    t0 = time.perf_counter()
    replay(ReplayConfig(paths=(folder,), save=out, max_tabs=4))
    return time.perf_counter() - t0


def run_naive(folder: Path, out: Path) -> float:
    """``rr.log`` per frame with a decoded image, and per-step scalars and arrows."""
    t0 = time.perf_counter()
    rec = rr.RecordingStream(L.APPLICATION_ID, recording_id=str(uuid.uuid4()))
    rec.save(out)
    px = SIZE / TABLE_M
    for path in list_episodes(folder):
        ep = EpisodeReader(path)
        root = L.episode_root(ep.facts.stream, ep.facts.episode_id)
        ac_steps, actions = ep.actions()
        st_steps, states = ep.states()
        action_at = dict(zip(ac_steps.tolist(), actions, strict=True))
        state_at = dict(zip(st_steps.tolist(), states, strict=True))
        times = {m.step: m.log_time_ns for m in ep.messages("/observation/image")}
        for step, img in ep.iter_images():
            rec.set_time(L.TIMELINE_STEP, sequence=step)
            rec.set_time(L.TIMELINE_LOG_TIME, timestamp=np.datetime64(times[step], "ns"))
            rec.log(f"{root}/observation/image", rr.Image(img))
            state = state_at.get(step)
            if state is not None:
                for name, value in zip(ep.facts.state_names, state, strict=True):
                    rec.log(f"{root}/state/{name}", rr.Scalars(value))
            action = action_at.get(step)
            if action is not None:
                for name, value in zip(ep.facts.action_names, action, strict=True):
                    rec.log(f"{root}/action/{name}", rr.Scalars(value))
                b = int(action[0])
                origin = ([(state[2 * b] / TABLE_M + 0.5) * SIZE,
                           (0.5 - state[2 * b + 1] / TABLE_M) * SIZE]
                          if state is not None else [0.0, 0.0])
                rec.log(f"{root}/observation/action",
                        rr.Arrows2D(origins=[origin], vectors=[[action[1] * px, -action[2] * px]]))
    rec.flush()
    rec.disconnect()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; prints a table and JSON."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--frames", type=int, default=200, help="frames per episode")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path, help="also write the JSON result here")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="vpa-bench-replay-") as tmp:
        folder = Path(tmp) / "dataset"
        folder.mkdir()
        t0 = time.perf_counter()
        frames = make_dataset(folder, args.episodes, args.frames)
        write_s = time.perf_counter() - t0
        dataset_bytes = sum(p.stat().st_size for p in folder.iterdir())
        runs: dict[str, list[float]] = {"columns": [], "rr.log": []}
        sizes: dict[str, int] = {}
        for r in range(args.repeats):
            for name, fn in (("columns", run_columns), ("rr.log", run_naive)):
                out = Path(tmp) / f"{name.replace('.', '_')}-{r}.rrd"
                runs[name].append(fn(folder, out))
                sizes[name] = out.stat().st_size
                out.unlink()

    result: dict[str, Any] = {
        "episodes": args.episodes, "frames": frames, "image": [SIZE, SIZE, 3],
        "repeats": args.repeats, "dataset_bytes": dataset_bytes,
        "dataset_write_s": round(write_s, 3),
        "python": platform.python_version(), "rerun_sdk": rr.__version__,
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "paths": {}}
    for name, secs in runs.items():
        med = statistics.median(secs)
        result["paths"][name] = {"seconds_median": round(med, 4),
                                 "seconds_all": [round(s, 4) for s in secs],
                                 "frames_per_s": round(frames / med, 1),
                                 "rrd_bytes": sizes[name]}
    speedup = (result["paths"]["columns"]["frames_per_s"]
               / result["paths"]["rr.log"]["frames_per_s"])
    result["speedup"] = round(speedup, 2)

    print(f"{frames} frames ({args.episodes} episodes × {args.frames}, 64×64 RGB PNG), "
          f"median of {args.repeats}")
    print(f"{'path':<10} {'seconds':>9} {'frames/s':>10} {'rrd MiB':>9}")
    for name, r in result["paths"].items():
        print(f"{name:<10} {r['seconds_median']:>9.3f} {r['frames_per_s']:>10.0f} "
              f"{r['rrd_bytes'] / 2**20:>9.2f}")
    print(f"speedup: {speedup:.1f}×")
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
