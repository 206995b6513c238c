"""Benchmark loading and conversion: cold (decode MCAP) vs warm (frame cache) vs the ceiling.

    python tools/bench_load.py                 # 20k frames per dataset, bags of 300 VGA frames
    python tools/bench_load.py --quick         # small sizes (a smoke run, seconds)
    python tools/bench_load.py --json out.json # also write the JSON there

Everything runs pinned to one CPU core (torch and OpenCV with one thread), best of --repeat.

(a) cold: decode every episode from MCAP (``vpa.data.frames.read_episode``, the path of
    ``vpa build``: chunks parsed from the bytes, PNGs inflated and un-filtered with numpy) in
    frames/s, against the full-scan path in the same run (``read_episode_scanned``:
    ``EpisodeReader`` + OpenCV), with a split into chunk parse and PNG decode; the log layer's
    own ``EpisodeReader.frames()`` for comparison; and samples/s into batches of 64 pairs
    (decode + batch) — target >= 40k frames/s on the sim frames.
(b) warm: ``ObservationPairs`` / ``LabelledTriples`` through ``BatchLoader`` (batch 64, 64×64)
    from the page-cached frame cache, in samples/s (one sample = an (o, o') pair): uint8
    batches (``as_uint8=True``: what a trainer moves to its device and converts there) against
    gather-only (the same rows gathered from a plain in-memory array) — target >= 0.25×; float
    batches (converted on this CPU) against the ceiling: the same gathers converted the same
    way — target >= 0.5×.
(c) conversion: ``convert_rosbag`` messages/s against ``AnyReader`` reading (and
    deserialising) the same bag — target >= 0.8× — and against AnyReader also decoding every
    image: VGA rgb8 or JPEG images + Float32MultiArray actions at 30 Hz, in ROS1 / ROS2
    sqlite3 / ROS2 mcap. On one core (``workers=0``), and with the ``vpa convert`` default of
    worker threads (decoding and preprocessing while the bag is read) and every core allowed.

Datasets: ``sim`` = two-block frames from the simulator (flat renders, ~300 B PNG), ``camera``
= textured synthetic frames (~5-9 KB PNG, like converted camera images).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import shutil
import struct
import sys
import tempfile
import time
import zlib
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vpa.data.build import build_index  # noqa: E402
from vpa.data.frames import read_episode, read_episode_scanned  # noqa: E402
from vpa.data.index import DatasetIndex  # noqa: E402
from vpa.data.loaders import (  # noqa: E402
    BatchLoader,
    LabelledTriples,
    ObservationPairs,
    SortedBatchSampler,
)
from vpa.images import to_tensor  # noqa: E402
from vpa.log import EpisodeFacts, EpisodeReader, EpisodeWriter  # noqa: E402
from vpa.log.chunks import read_chunks  # noqa: E402

BATCH = 64


def best(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    """(best wall time, last result) of ``repeat`` calls."""
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def best_interleaved(fns: dict[str, Callable[[], Any]], repeat: int,
                     clock: Callable[[], float] = time.perf_counter) -> dict[str, float]:
    """Best wall time (or ``clock`` time) of each function, the functions taking turns (so
    that a load spike on a shared machine hits all of them alike)."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            t = clock()
            fn()
            times[k].append(clock() - t)
    return {k: min(v) for k, v in times.items()}


def all_cores(fn: Callable[[], Any]) -> Callable[[], Any]:
    """``fn`` run with every core of the machine allowed (then pinned back)."""
    def run() -> Any:
        pinned = os.sched_getaffinity(0)
        os.sched_setaffinity(0, ALL_CORES)
        try:
            return fn()
        finally:
            os.sched_setaffinity(0, pinned)
    return run


ALL_CORES = os.sched_getaffinity(0)


# --- datasets ------------------------------------------------------------------------------------

def sim_frames(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` two-block frames and actions from the simulator (random pokes, numpy renderer);
    a synthetic stand-in when the simulator is not available."""
    try:
        from vpa.sim.registry import make_env
    except ImportError:  # pragma: no cover - the sim is part of vpa
        return camera_frames(n)
    env = make_env("two-block", renderer="numpy")
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    frames, actions = [], []
    for i in range(n):
        if i % 50 == 0:
            obs, _ = env.reset(seed=i)
        a = env.sample_action(rng)
        frames.append(obs)
        actions.append(np.asarray(a, dtype=np.float64))
        obs, *_ = env.step(a)
    return np.stack(frames), np.stack(actions)


def camera_frames(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` textured 64×64 frames (smooth shading, a moving rope-like stroke, mild noise)."""
    rng = np.random.default_rng(1)
    y, x = np.mgrid[0:64, 0:64].astype(np.float32)
    base = np.stack([90 + 0.6 * x, 120 + 0.3 * y, 70 + 0.2 * (x + y)], axis=2)
    out = np.empty((n, 64, 64, 3), np.uint8)
    for i in range(n):
        img = base + rng.normal(0, 2.0, base.shape)
        t = i * 0.07
        cx = 32 + 20 * np.sin(t + y[:, 0] / 12)
        mask = np.abs(x - cx[:, None]) < 2.5
        img[mask] = (230, 225, 210)
        out[i] = np.clip(img, 0, 255).astype(np.uint8)
    return out, rng.normal(0, 0.1, (n, 2))


def write_dataset(folder: Path, frames: np.ndarray, actions: np.ndarray, length: int) -> int:
    folder.mkdir(parents=True)
    names = tuple(f"a{j}" for j in range(actions.shape[1]))
    n_eps = len(frames) // length
    for e in range(n_eps):
        facts = EpisodeFacts(episode_id=f"bench-{e:04d}", stream="labelled", domain="bench",
                             source="bench", action_names=names,
                             image_shape=(int(frames.shape[1]), int(frames.shape[2]),
                                          int(frames.shape[3])))
        with EpisodeWriter(folder, facts) as w:  # the recorder's defaults (flush_every 8, lz4)
            for s in range(length):
                i = e * length + s
                w.image(s, frames[i], log_time_ns=1_000_000_000 + i * 100_000_000)
                if s < length - 1:
                    w.action(s, actions[i], log_time_ns=1_000_000_000 + i * 100_000_000)
    return n_eps * length


# --- (a) cold ------------------------------------------------------------------------------------

def bench_cold(folder: Path, repeat: int) -> dict[str, Any]:
    files = sorted(folder.glob("*.mcap"))

    def decode_all() -> list[np.ndarray]:
        return [read_episode(p).frames for p in files]

    def decode_scanned() -> list[np.ndarray]:
        return [read_episode_scanned(p).frames for p in files]

    def scan_all() -> int:
        return sum(EpisodeReader(p).steps for p in files)

    def chunks_all() -> int:
        return sum(len(read_chunks(p).payloads("/observation/image")) for p in files)

    def log_layer_frames() -> int:
        return sum(len(EpisodeReader(p).frames()[1]) for p in files)

    def decode_and_batch() -> int:
        samples = 0
        for p in files:
            frames = read_episode(p).frames
            a = np.arange(len(frames) - 1)
            for start in range(0, len(a), BATCH):
                idx = a[start : start + BATCH]
                to_tensor(frames[idx])
                to_tensor(frames[idx + 1])
                samples += len(idx)
        return samples

    _, frames = best(decode_all, 1)
    n = sum(len(f) for f in frames)
    t = best_interleaved({"decode": decode_all, "scanned": decode_scanned, "scan": scan_all,
                          "chunks": chunks_all}, repeat)
    cpu = best_interleaved({"decode": decode_all, "scanned": decode_scanned}, repeat,
                           clock=time.process_time)
    t_log, _ = best(log_layer_frames, repeat)
    t_batch, samples = best(decode_and_batch, repeat)
    prof = cProfile.Profile()
    prof.enable()
    decode_all()
    prof.disable()
    stats = pstats.Stats(prof)
    top = sorted(((v[3], f"{Path(k[0]).name}:{k[2]}") for k, v in stats.stats.items()),  # type: ignore[attr-defined]
                 reverse=True)
    by_fn = {name: round(100 * ct / max(stats.total_tt, 1e-9), 1)  # type: ignore[attr-defined]
             for ct, name in top if any(s in name for s in (
                 "read_chunks", "_records", "decompress", "decode", "_inflate",
                 "read_episode", "_read_fast", "_vectors_fast", "_by_step"))}
    return {"frames": n, "frames_per_s": n / t["decode"],
            "scanned_frames_per_s": n / t["scanned"],
            "fast_over_scanned": t["scanned"] / t["decode"],
            "frames_per_cpu_s": n / cpu["decode"], "scanned_frames_per_cpu_s": n / cpu["scanned"],
            "scan_frames_per_s": n / t["scan"], "chunks_frames_per_s": n / t["chunks"],
            "decode_only_frames_per_s": n / max(t["decode"] - t["chunks"], 1e-9),
            "log_layer_frames_per_s": n / t_log, "samples_per_s_into_batches": samples / t_batch,
            "profile_cumulative_pct": dict(list(by_fn.items())[:12])}


def bench_decode_options(frames: np.ndarray, repeat: int) -> dict[str, Any]:
    """Frames/s of one episode's image decoding, by the ways to store and decode a frame:
    OpenCV's PNG decoder, zlib or libdeflate inflate + the running sum of the "up" filter
    (our fast path), and raw frames in MCAP-sized chunks of 8 compressed with lz4 or zstd (a
    format we do not write; for comparison), with the bytes each needs per frame."""
    import deflate
    import lz4.frame
    import zstandard

    from vpa.log.schema import encode_png

    n, (h, w, c) = len(frames), frames.shape[1:]
    pngs = [encode_png(f) for f in frames]
    idats = []
    for p in pngs:  # our writer's PNGs: signature, IHDR, IDAT..., IEND
        pos, parts = 8, []
        while pos < len(p):
            (size,) = struct.unpack_from(">I", p, pos)
            if p[pos + 4 : pos + 8] == b"IDAT":
                parts.append(p[pos + 8 : pos + 8 + size])
            pos += 12 + size
        idats.append(b"".join(parts))
    row = 1 + w * c
    lz4_chunks = [lz4.frame.compress(frames[i : i + 8].tobytes()) for i in range(0, n, 8)]
    zstd_chunks = [zstandard.ZstdCompressor(level=3).compress(frames[i : i + 8].tobytes())
                   for i in range(0, n, 8)]
    out = np.empty_like(frames)

    def unfilter(raw: bytes) -> None:
        rows = np.frombuffer(raw, np.uint8).reshape(n, h, row)
        flat = out.reshape(n, h, w * c)
        flat[:, 0] = rows[:, 0, 1:]
        for r in range(1, h):
            np.add(flat[:, r - 1], rows[:, r, 1:], out=flat[:, r])

    def opencv() -> None:
        for i, p in enumerate(pngs):
            bgr = cv2.imdecode(np.frombuffer(p, np.uint8), cv2.IMREAD_COLOR)
            assert bgr is not None
            cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB, dst=out[i])

    def zlib_up() -> None:
        unfilter(b"".join([zlib.decompress(d) for d in idats]))

    def libdeflate_up() -> None:
        unfilter(b"".join([deflate.zlib_decompress(d, h * row) for d in idats]))

    def raw_chunks(chunks: list[bytes], decompress: Callable[[bytes], bytes]) -> None:
        for j, chunk in enumerate(chunks):
            block = np.frombuffer(decompress(chunk), np.uint8).reshape(-1, h, w, c)
            out[8 * j : 8 * j + len(block)] = block

    zstd = zstandard.ZstdDecompressor()
    fns: dict[str, Callable[[], Any]] = {
        "png_opencv": opencv, "png_zlib_up": zlib_up, "png_libdeflate_up": libdeflate_up,
        "raw_lz4": partial(raw_chunks, lz4_chunks, lz4.frame.decompress),
        "raw_zstd": partial(raw_chunks, zstd_chunks, zstd.decompress)}
    libdeflate_up()
    assert np.array_equal(out, frames)
    t = best_interleaved(fns, repeat, clock=time.process_time)
    size = {"png_opencv": sum(map(len, pngs)) / n, "raw_lz4": sum(map(len, lz4_chunks)) / n,
            "raw_zstd": sum(map(len, zstd_chunks)) / n}
    size["png_zlib_up"] = size["png_libdeflate_up"] = size["png_opencv"]
    return {k: {"frames_per_cpu_s": n / v, "over_opencv": t["png_opencv"] / v,
                "bytes_per_frame": size[k]} for k, v in t.items()}


# --- (b) warm ------------------------------------------------------------------------------------

def bench_warm(folder: Path, repeat: int) -> dict[str, Any]:
    """Warm loading: uint8 batches (what a trainer moves to its device and converts there)
    against gather-only, float batches (converted here, on the CPU) against the ceiling."""
    index = DatasetIndex.open(folder)
    out: dict[str, Any] = {}
    mem = np.array(index.frames)  # the ceiling's plain in-memory array of the same frames
    for name, make in (("pairs", ObservationPairs), ("triples", LabelledTriples)):
        ds_float, ds_u8 = make(index, split=None), make(index, split=None, as_uint8=True)
        loader = BatchLoader(ds_float, batch_size=BATCH, seed=0)
        loader_u8 = BatchLoader(ds_u8, batch_size=BATCH, seed=0)
        for _ in loader_u8:  # warm the page cache
            pass

        def warm(loader: BatchLoader = loader) -> int:
            return sum(b["o"].shape[0] for b in loader)

        def warm_u8(loader: BatchLoader = loader_u8) -> int:
            return sum(b["o"].shape[0] for b in loader)

        sampler = SortedBatchSampler(len(ds_float), BATCH, seed=0)
        batches = list(sampler.batches())
        rows = list(ds_float.rows.values())

        def ceiling(batches: list[np.ndarray] = batches,
                    rows: list[np.ndarray] = rows) -> int:
            n = 0
            for idx in batches:
                for r in rows:
                    to_tensor(mem[r[idx]])
                n += len(idx)
            return n

        def gather_only(batches: list[np.ndarray] = batches,
                        rows: list[np.ndarray] = rows) -> int:
            n = 0
            for idx in batches:
                for r in rows:
                    mem[r[idx]]
                n += len(idx)
            return n

        n = warm_u8()
        t = best_interleaved({"warm_u8": warm_u8, "gather": gather_only, "warm": warm,
                              "ceiling": ceiling}, repeat)
        out[name] = {"samples": n, "warm_uint8_samples_per_s": n / t["warm_u8"],
                     "gather_only_samples_per_s": n / t["gather"],
                     "warm_uint8_over_gather_only": t["gather"] / t["warm_u8"],
                     "warm_float_samples_per_s": n / t["warm"],
                     "ceiling_samples_per_s": n / t["ceiling"],
                     "warm_float_over_ceiling": t["ceiling"] / t["warm"],
                     "warm_float_over_gather_only": t["gather"] / t["warm"]}
    return out


# --- (c) rosbag ----------------------------------------------------------------------------------

def write_vga_bag(path: Path, storage: str, frames: int, encoding: str = "rgb8") -> int:
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        w: Any = Writer1(path)
    else:
        plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
        w = Writer2(path, version=9, storage_plugin=plugin)
    w.open()
    T = store.types
    img_type = "sensor_msgs/msg/Image" if encoding == "rgb8" else \
        "sensor_msgs/msg/CompressedImage"
    ci = w.add_connection("/camera/image_raw", img_type, typestore=store)
    ca = w.add_connection("/action", "std_msgs/msg/Float32MultiArray", typestore=store)
    y, x = np.mgrid[0:480, 0:640]
    base = np.stack([(x // 3) % 256, (y // 2) % 256, ((x + y) // 5) % 256], 2).astype(np.uint8)
    ser = store.serialize_ros1 if ros1 else store.serialize_cdr
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    for i in range(frames):
        t = 1_000_000_000 + i * 33_333_333
        img = np.roll(base, i * 3, axis=1)
        stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
        header = (T["std_msgs/msg/Header"](seq=i, stamp=stamp, frame_id="cam") if ros1
                  else T["std_msgs/msg/Header"](stamp=stamp, frame_id="cam"))
        if encoding == "rgb8":
            msg = T[img_type](header=header, height=480, width=640, encoding="rgb8",
                              is_bigendian=0, step=1920, data=img.ravel())
        else:
            _, buf = cv2.imencode(".jpg", img[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])
            msg = T[img_type](header=header, format="jpeg", data=buf.ravel())
        w.write(ci, t, ser(msg, img_type))
        act = T["std_msgs/msg/Float32MultiArray"](layout=layout,
                                                  data=np.array([0.1, i], np.float32))
        w.write(ca, t + 5_000_000, ser(act, "std_msgs/msg/Float32MultiArray"))
    w.close()
    return 2 * frames


def bench_rosbag(work: Path, frames: int, repeat: int) -> dict[str, Any]:
    """Conversion against rosbags' AnyReader on the same bag, for every bag kind (ROS 1,
    ROS 2 sqlite3, ROS 2 mcap) with raw rgb8 and JPEG images: messages/s of AnyReader reading
    and deserialising every message (the target's baseline), of AnyReader also decoding each
    image to pixels (what any converter must do), and of ``convert_rosbag`` on this core
    (``workers=0``; also as a ratio of CPU time) and with the CLI's default worker threads and
    every core allowed."""
    from rosbags.highlevel import AnyReader

    from vpa.ingest.convert_spec import ConvertSpec, TopicsSpec
    from vpa.ingest.preprocess import Preprocess
    from vpa.ingest.ros_images import decode_image
    from vpa.ingest.rosbag import convert_rosbag, default_workers

    spec = ConvertSpec(
        topics=TopicsSpec(image="/camera/image_raw", action="/action"),
        preprocess=Preprocess.from_dict({"steps": [
            {"op": "crop", "x": 80, "y": 0, "width": 480, "height": 480}]}))
    workers = default_workers(len(ALL_CORES))
    out: dict[str, Any] = {"workers": workers, "cores": len(ALL_CORES)}
    for storage in ("ros1", "sqlite3", "mcap"):
        for encoding in ("rgb8", "jpeg"):
            bag = work / (f"{storage}-{encoding}" + (".bag" if storage == "ros1" else ""))
            n = write_vga_bag(bag, storage, frames, encoding)

            def read(bag: Path = bag, decode: bool = False) -> int:
                count = 0
                with AnyReader([bag]) as r:
                    for conn, _, raw in r.messages():
                        msg = r.deserialize(raw, conn.msgtype)
                        if decode and "Image" in conn.msgtype:
                            decode_image(conn.msgtype, msg)
                        count += 1
                return count

            def convert(bag: Path = bag, workers: int = 0) -> int:
                dest = work / "converted"
                shutil.rmtree(dest, ignore_errors=True)
                return convert_rosbag([bag], spec, dest, workers=workers).messages

            m, m2 = read(), convert()  # (also fills the page cache)
            assert m == m2 == n
            t = best_interleaved({"read": read, "read_decode": partial(read, bag, True),
                                  "convert": convert,
                                  "convert_w": all_cores(partial(convert, bag, workers))},
                                 repeat)
            # CPU time: on a shared machine steadier than wall time for work in one thread
            cpu = best_interleaved({"read": read, "convert": convert}, repeat,
                                   clock=time.process_time)
            out[f"{storage}-{encoding}"] = {
                "messages": n, "bag_mb": round(sum(f.stat().st_size for f in (
                    [bag] if bag.is_file() else bag.iterdir())) / 2**20, 1),
                "anyreader_msgs_per_s": n / t["read"],
                "anyreader_decode_msgs_per_s": n / t["read_decode"],
                "convert_msgs_per_s": n / t["convert"],
                "convert_over_anyreader": t["read"] / t["convert"],
                "convert_over_anyreader_decode": t["read_decode"] / t["convert"],
                "convert_over_anyreader_cpu": cpu["read"] / cpu["convert"],
                "convert_workers_msgs_per_s": n / t["convert_w"],
                "convert_workers_over_anyreader": t["read"] / t["convert_w"],
                "convert_workers_over_anyreader_decode": t["read_decode"] / t["convert_w"]}
            shutil.rmtree(bag, ignore_errors=True) if bag.is_dir() else bag.unlink()
    return out


def print_conversion(r: dict[str, Any]) -> None:
    """The conversion table: ratios against AnyReader (target >= 0.8)."""
    w = r["workers"]
    print(f"conversion (VGA, {r['cores']} cores)  AnyReader msg/s  +decode msg/s  "
          f"convert msg/s  /AnyReader (>= 0.8)  CPU time  /+decode  workers={w} msg/s  "
          "/AnyReader  /+decode")
    for name, d in r.items():
        if not isinstance(d, dict):
            continue
        print(f"{name:24}  {d['anyreader_msgs_per_s']:15.0f}  "
              f"{d['anyreader_decode_msgs_per_s']:13.0f}  {d['convert_msgs_per_s']:13.0f}  "
              f"{d['convert_over_anyreader']:19.2f}  {d['convert_over_anyreader_cpu']:8.2f}  "
              f"{d['convert_over_anyreader_decode']:8.2f}  "
              f"{d['convert_workers_msgs_per_s']:{len(str(w)) + 14}.0f}  "
              f"{d['convert_workers_over_anyreader']:10.2f}  "
              f"{d['convert_workers_over_anyreader_decode']:8.2f}")


# --- main ----------------------------------------------------------------------------------------

def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=20_000, help="frames per dataset")
    ap.add_argument("--episode-len", type=int, default=200)
    ap.add_argument("--bag-frames", type=int, default=300, help="VGA frames per bag")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="small sizes, one repeat")
    ap.add_argument("--only", choices=("datasets", "rosbag"), help="run one part")
    ap.add_argument("--json", type=Path, help="also write the JSON to this file")
    ap.add_argument("--no-pin", action="store_true",
                    help="do not pin to one core (the 1-worker conversion needs a second)")
    ap.add_argument("--work", type=Path, help="work folder (default: a temporary one)")
    args = ap.parse_args()
    if args.quick:
        args.frames, args.episode_len, args.bag_frames, args.repeat = 2000, 100, 30, 1
    core = sorted(os.sched_getaffinity(0))[0]
    if not args.no_pin:
        os.sched_setaffinity(0, {core})
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    work = args.work or Path(tempfile.mkdtemp(prefix="vpa-bench-load-"))
    results: dict[str, Any] = {"config": {"frames": args.frames, "episode_len": args.episode_len,
                                          "batch": BATCH, "repeat": args.repeat,
                                          "cpu_core": core, "bag_frames": args.bag_frames}}
    try:
        datasets = () if args.only == "rosbag" else (("sim", sim_frames),
                                                     ("camera", camera_frames))
        for name, make in datasets:
            folder = work / name
            frames, actions = make(args.frames)
            t, n = best(partial(write_dataset, folder, frames, actions, args.episode_len), 1)
            size = sum(p.stat().st_size for p in folder.glob("*.mcap"))
            r: dict[str, Any] = {"frames": n, "bytes_per_frame": size / n,
                                 "write_frames_per_s": n / t}
            r["cold"] = bench_cold(folder, args.repeat)
            r["decode_options"] = bench_decode_options(frames[: args.episode_len], args.repeat)
            t_build, _ = best(partial(build_index, folder, full=True), 1)
            r["build_s"] = t_build
            r["build_frames_per_s"] = n / t_build
            r["warm"] = bench_warm(folder, args.repeat)
            results[name] = r
        if args.only in (None, "rosbag"):
            results["rosbag"] = bench_rosbag(work, args.bag_frames, args.repeat)
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    print_table(results)
    text = json.dumps(results, indent=None, default=float)
    print(text)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2, default=float))
    return 0


def print_table(r: dict[str, Any]) -> None:
    if "sim" in r:
        print_datasets(r)
    if "rosbag" in r:
        print_conversion(r["rosbag"])
    print()


def print_datasets(r: dict[str, Any]) -> None:
    rows: list[tuple[str, ...]] = [("measure", "sim", "camera", "target")]
    for label, get, target in (
        ("bytes/frame on disk", lambda d: d["bytes_per_frame"], ""),
        ("cold: decode frames/s (read_episode)", lambda d: d["cold"]["frames_per_s"],
         ">= 40000 (sim)"),
        ("cold: full-scan path frames/s", lambda d: d["cold"]["scanned_frames_per_s"], ""),
        ("cold: decode frames per CPU-second", lambda d: d["cold"]["frames_per_cpu_s"],
         ">= 40000 (sim)"),
        ("cold: full-scan path frames per CPU-second",
         lambda d: d["cold"]["scanned_frames_per_cpu_s"], ""),
        ("cold: read_episode / full-scan path", lambda d: d["cold"]["fast_over_scanned"], ""),
        ("cold: chunk parse only frames/s", lambda d: d["cold"]["chunks_frames_per_s"], ""),
        ("cold: EpisodeReader scan frames/s", lambda d: d["cold"]["scan_frames_per_s"], ""),
        ("cold: PNG decode + vectors frames/s",
         lambda d: d["cold"]["decode_only_frames_per_s"], ""),
        ("cold: EpisodeReader.frames() frames/s",
         lambda d: d["cold"]["log_layer_frames_per_s"], ""),
        ("cold: samples/s into batches", lambda d: d["cold"]["samples_per_s_into_batches"], ""),
        ("build: frames/s", lambda d: d["build_frames_per_s"], ""),
    ):
        rows.append((label, *(_fmt(get(r[k])) for k in ("sim", "camera")), target))
    for kind in ("pairs", "triples"):
        for label, key, target in (
            ("warm uint8: samples/s", "warm_uint8_samples_per_s", ""),
            ("gather-only: samples/s", "gather_only_samples_per_s", ""),
            ("warm uint8 / gather-only", "warm_uint8_over_gather_only", ">= 0.25"),
            ("warm float: samples/s", "warm_float_samples_per_s", ""),
            ("warm float / ceiling", "warm_float_over_ceiling", ">= 0.5"),
            ("warm float / gather-only", "warm_float_over_gather_only", ""),
        ):
            rows.append((f"{label} ({kind})",
                         *(_fmt(r[k]["warm"][kind][key]) for k in ("sim", "camera")), target))
    width = [max(len(row[i]) for row in rows) for i in range(4)]
    for row in rows:
        print("  ".join(c.ljust(width[i]) for i, c in enumerate(row)))
    print()
    print("decoding one episode's frames   sim: frames/CPU-s  x OpenCV  B/frame   "
          "camera: frames/CPU-s  x OpenCV  B/frame")
    for way in r["sim"]["decode_options"]:
        cells = []
        for k in ("sim", "camera"):
            d = r[k]["decode_options"][way]
            cells.append(f"{d['frames_per_cpu_s']:18,.0f}  {d['over_opencv']:8.2f}  "
                         f"{d['bytes_per_frame']:7,.0f}")
        print(f"{way:30}  " + "   ".join(cells))
    print()


def _fmt(v: float) -> str:
    return f"{v:.2f}" if v < 10 else f"{v:,.0f}"


if __name__ == "__main__":
    sys.exit(main())
