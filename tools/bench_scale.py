"""Benchmark scaling out: episodes/s locally and on Ray, recording into S3 against a folder.

    python tools/bench_scale.py                 # needs the ray and s3 extras
    python tools/bench_scale.py --episodes 24 --steps 20 --json

(a) episodes/s of the same spec recorded in this process (``vpa record``), by the local pool
    (``--workers 2``, its process start-up included), and on a local Ray instance with 1 and
    2 CPUs (``--ray``; the instance's start-up and the workers' first import timed apart). The
    per-episode overhead of a Ray task is ``(t_ray1 - t_serial) / episodes``, and the ratio
    ``t_ray1 / t_serial`` (1 CPU each, same process, same episodes).
    The pure cost of a task: ``NOOP_TASKS`` tasks that return at once, through the same
    ``Backend.map``.
(b) episodes/s (and transitions/s) recording into a bucket of a local S3 server (moto,
    127.0.0.1) against a local folder, in this process, same spec.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import socket
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# One BLAS/OpenMP thread here as in the Ray workers (set before numpy loads): the same work.
os.environ.setdefault("OMP_NUM_THREADS", "1")

from vpa.parallel import Ray  # noqa: E402
from vpa.record.recorder import record  # noqa: E402
from vpa.record.spec import RecorderSpec, parse_spec  # noqa: E402


def _spec(episodes: int, steps: int, seed: int) -> RecorderSpec:
    text = ('[source]\ndomain = "block-wall"\nimage_size = 64\n[policy]\nname = "random-poke"\n'
            f'[record]\nstream = "labelled"\nepisodes = {episodes}\n'
            f'steps_per_episode = {steps}\nseed = {seed}\n')
    return parse_spec(text, name=f"bench-scale-{seed}")


REPEATS = 2  # the best of: the machine is shared, the fastest run is the least disturbed


def _timed(spec: RecorderSpec, folder: str | Path, backend: Any = None,
           workers: int = 1) -> float:
    best = float("inf")
    for r in range(REPEATS):
        t0 = time.perf_counter()
        summary = record(spec, f"{folder}-{r}", progress=False, backend=backend,
                         workers=workers)
        best = min(best, time.perf_counter() - t0)
        if summary.episodes != spec.episodes:
            raise SystemExit(f"{folder}: {summary.episodes}/{spec.episodes} episodes recorded")
    return best


NOOP_TASKS = 200


def _noop(item: int, attempt: int) -> int:
    return item


def _ray(spec: RecorderSpec, base: Path, cpus: int) -> tuple[float, float, float]:
    """(start-up s, recording s, s per no-op task) on a local instance of ``cpus`` CPUs."""
    t0 = time.perf_counter()
    backend = Ray(num_cpus=cpus)
    startup = time.perf_counter() - t0
    try:
        # a first, small map starts the workers (a cold worker imports vpa and pybullet)
        _timed(_spec(2 * cpus, 2, 99), base / f"warm-{cpus}", backend)
        t0 = time.perf_counter()
        if sorted(r for _, r in backend.map(_noop, list(range(NOOP_TASKS)))) != list(
                range(NOOP_TASKS)):
            raise SystemExit("Ray lost a no-op task")
        per_task = (time.perf_counter() - t0) / NOOP_TASKS
        return startup, _timed(spec, base / f"ray-{cpus}", backend), per_task
    finally:
        backend.close()


def _s3(spec: RecorderSpec, base: Path) -> tuple[float, float]:
    from moto.server import ThreadedMotoServer

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    logging.getLogger("werkzeug").setLevel(logging.ERROR)  # one line per request otherwise
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    os.environ.update({"AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}",
                       "AWS_ACCESS_KEY_ID": "bench", "AWS_SECRET_ACCESS_KEY": "bench",
                       "AWS_DEFAULT_REGION": "us-east-1", "VPA_CACHE": str(base / "cache")})
    try:
        import s3fs

        s3fs.S3FileSystem.clear_instance_cache()
        s3fs.S3FileSystem().mkdir("bench")
        folder = _timed(spec, base / "folder")
        bucket = _timed(spec, "s3://bench/ds")
        return folder, bucket
    finally:
        server.stop()


def main() -> int:
    """Run the benchmark; print the table (and one JSON line with --json)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--steps", type=int, default=100, help="transitions per episode")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    spec = _spec(args.episodes, args.steps, 1)
    n = args.episodes
    res: dict[str, Any] = {"episodes": n, "steps": args.steps, "cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory(prefix="vpa-bench-scale-") as tmp:
        base = Path(tmp)
        _timed(_spec(2, 2, 97), base / "warm")  # imports, the first pybullet client
        res["serial_s"] = _timed(spec, base / "serial")  # `vpa record`, this process
        res["pool2_s"] = _timed(spec, base / "pool2", workers=2)  # `--workers 2`, start-up in
        res["ray1_startup_s"], res["ray1_s"], res["ray1_noop_task_s"] = _ray(spec, base, 1)
        res["ray2_startup_s"], res["ray2_s"], res["ray2_noop_task_s"] = _ray(spec, base, 2)
        res["folder_s"], res["s3_s"] = _s3(spec, base)
    res["ray_overhead_ms_per_episode"] = 1000 * (res["ray1_s"] - res["serial_s"]) / n
    res["ray1_over_serial"] = res["ray1_s"] / res["serial_s"]
    res["ray2_over_pool2"] = res["ray2_s"] / res["pool2_s"]
    res["s3_over_folder"] = res["s3_s"] / res["folder_s"]
    rows = [("this process (1 CPU)", res["serial_s"]), ("local pool, 2 processes", res["pool2_s"]),
            ("Ray, 1 CPU", res["ray1_s"]), ("Ray, 2 CPUs", res["ray2_s"]),
            ("into a local folder", res["folder_s"]), ("into S3 (moto, 127.0.0.1)", res["s3_s"])]
    print(f"{n} block-wall episodes of {args.steps} transitions, {os.cpu_count()} CPUs")
    print(f"{'where':28} {'seconds':>8} {'episodes/s':>11} {'transitions/s':>14}")
    for name, sec in rows:
        print(f"{name:28} {sec:8.2f} {n / sec:11.1f} {n * args.steps / sec:14.0f}")
    print(f"Ray start-up: {res['ray1_startup_s']:.1f} s (1 CPU), {res['ray2_startup_s']:.1f} s "
          "(2 CPUs), not in the figures above")
    print(f"Ray no-op task: {1000 * res['ray1_noop_task_s']:.2f} ms (1 CPU), "
          f"{1000 * res['ray2_noop_task_s']:.2f} ms (2 CPUs), {NOOP_TASKS} tasks through "
          "Backend.map")
    print(f"Ray per-task overhead: {res['ray_overhead_ms_per_episode']:.1f} ms/episode; "
          f"Ray 1 CPU / this process {res['ray1_over_serial']:.2f}x, Ray 2 CPUs / pool of 2 "
          f"{res['ray2_over_pool2']:.2f}x; S3 / folder {res['s3_over_folder']:.2f}x")
    if args.json:
        print(json.dumps({k: round(v, 4) if isinstance(v, float) else v
                          for k, v in res.items()}, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
