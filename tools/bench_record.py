"""Benchmark recording: logging overhead, writer vs bare MCAP, throughput, a 30k-transition run.

    python tools/bench_record.py            # everything (the 30k run takes ~20 s on 2 cores)
    python tools/bench_record.py --quick    # skip (d)
    python tools/bench_record.py --json     # the table, then one JSON line

(a) overhead = time(sim + render + log) / time(sim + render) on the same seeded episodes,
    per domain and renderer; target <= 1.15.
(b) EpisodeWriter vs the bare ``mcap.writer.Writer`` writing the same pre-encoded PNG/CDR
    bytes, same chunking (a chunk per ``flush_every`` steps) and compression, one file per
    episode; the bare writer with and without our fsync + publish; target >= 0.7x.
(c) recording throughput per domain (transitions/s, one worker) and bytes per frame on disk.
(d) 30k two-block transitions (the paper's 2k labelled + 28k observation) with 2 workers;
    target <= 90 s.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vpa.constants import TOPIC_ACTION, TOPIC_IMAGE, TOPIC_STATE  # noqa: E402
from vpa.log.container import COMPRESSION, McapFile, publish  # noqa: E402
from vpa.log.metadata import EpisodeFacts  # noqa: E402
from vpa.log.schema import (  # noqa: E402
    ACTION_TYPE,
    IMAGE_TYPE,
    STATE_TYPE,
    encode_image_msg,
    encode_msg,
    encode_png,
    schema_text,
)
from vpa.log.writer import EpisodeWriter  # noqa: E402
from vpa.record.episode import episode_seeds, record_episode  # noqa: E402
from vpa.record.policies import make_policy  # noqa: E402
from vpa.record.recorder import record  # noqa: E402
from vpa.record.spec import RecorderSpec, load_spec, parse_spec  # noqa: E402

DOMAIN_STEPS = {"two-block": 20, "block-wall": 20, "rope-static": 20, "rope-moving": 20}


def _spec(domain: str, policy: str = "random-poke", episodes: int = 10, steps: int = 20,
          renderer: str = "numpy") -> RecorderSpec:
    stream = "labelled" if policy == "random-poke" else "observation"
    text = (f'[source]\ndomain = "{domain}"\n[source.params]\nrenderer = "{renderer}"\n'
            f'[policy]\nname = "{policy}"\n[record]\nstream = "{stream}"\n'
            f"episodes = {episodes}\nsteps_per_episode = {steps}\nseed = 0\n")
    return parse_spec(text, name=f"bench-{domain}-{policy}")


@contextlib.contextmanager
def _fsync(enabled: bool) -> Iterator[None]:
    """With ``enabled=False``, ``os.fsync`` is a no-op (to separate disk from code)."""
    real = os.fsync
    if not enabled:
        os.fsync = lambda fd: None
    try:
        yield
    finally:
        os.fsync = real


# --- (a) logging overhead ---------------------------------------------------------------------

def _sim_only(env: Any, spec: RecorderSpec, indices: range) -> float:
    policy = make_policy(spec.policy)
    t0 = time.perf_counter()
    for i in indices:
        reset_seed, rng = episode_seeds(spec.seed, i)
        env.reset(reset_seed)
        if env.has_context:
            env.context()
        env.get_state()
        for _ in range(spec.steps_per_episode):
            policy.advance(env, rng)
            env.get_state()
    return time.perf_counter() - t0


def _sim_and_log(env: Any, spec: RecorderSpec, indices: range, folder: Path) -> float:
    policy = make_policy(spec.policy)
    t0 = time.perf_counter()
    for i in indices:
        record_episode(env, policy, spec, folder, i)
    return time.perf_counter() - t0


def bench_overhead(domain: str, renderer: str, episodes: int, repeats: int = 3
                   ) -> dict[str, Any]:
    """Best-of-``repeats`` times of the same seeded episodes: without logging, with logging,
    and with logging but fsync disabled (what the per-episode durability costs)."""
    from vpa.sim import make_env

    spec = _spec(domain, episodes=episodes, renderer=renderer)
    env = make_env(domain, renderer=renderer)
    sim_s, log_s, nosync_s = [], [], []
    try:
        for _ in range(repeats):  # interleaved: load on the machine hits all alike
            sim_s.append(_sim_only(env, spec, range(episodes)))
            with tempfile.TemporaryDirectory() as tmp:
                log_s.append(_sim_and_log(env, spec, range(episodes), Path(tmp)))
            with tempfile.TemporaryDirectory() as tmp, _fsync(False):
                nosync_s.append(_sim_and_log(env, spec, range(episodes), Path(tmp)))
    finally:
        env.close()
    sim, log, nosync = min(sim_s), min(log_s), min(nosync_s)
    steps = episodes * spec.steps_per_episode
    return {"domain": domain, "renderer": renderer, "transitions": steps,
            "sim_ms_per_step": 1e3 * sim / steps, "sim_log_ms_per_step": 1e3 * log / steps,
            "log_ms_per_step": 1e3 * (log - sim) / steps, "overhead": log / sim,
            "overhead_no_fsync": nosync / sim}


def profile_logging(episodes: int = 50) -> dict[str, float]:
    """Where the logging time of a two-block labelled step goes (microseconds per step)."""
    from vpa.sim import make_env

    env = make_env("two-block")
    rng = np.random.default_rng(0)
    env.reset(0)
    frames, actions, states = [], [], []
    for _ in range(200):
        obs, _, _, _, info = env.step(env.sample_action(rng))
        frames.append(obs)
        actions.append(info["action"])
        states.append(env.get_state())
    env.close()
    n = len(frames)
    out: dict[str, float] = {}
    t0 = time.perf_counter()
    pngs = [encode_png(f) for f in frames]
    out["png_encode_us"] = 1e6 * (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    for i, p in enumerate(pngs):
        encode_image_msg(p, i)
    out["image_cdr_us"] = 1e6 * (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    for i, a in enumerate(actions):
        encode_msg(ACTION_TYPE, step=i, data=np.asarray(a, dtype=np.float64))
    out["action_cdr_us"] = 1e6 * (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    for i, s in enumerate(states):
        encode_msg(STATE_TYPE, step=i, data=np.asarray(s, dtype=np.float64))
    out["state_cdr_us"] = 1e6 * (time.perf_counter() - t0) / n
    with tempfile.TemporaryDirectory() as tmp:
        spec = _spec("two-block", episodes=episodes)
        t0 = time.perf_counter()
        for e in range(episodes):
            facts = EpisodeFacts(episode_id=f"p{e}", stream="labelled", domain="two-block",
                                 source="sim", action_names=("a", "b", "c"),
                                 state_names=("s0", "s1", "s2", "s3"))
            w = EpisodeWriter(tmp, facts, spec_text=spec.text).open()
            w.finish()
        out["open_finish_us_per_episode"] = 1e6 * (time.perf_counter() - t0) / episodes
    return out


# --- (b) EpisodeWriter vs bare mcap ----------------------------------------------------------

def _episode_payload(steps: int = 20) -> tuple[list[bytes], list[np.ndarray], list[np.ndarray]]:
    from vpa.sim import make_env

    env = make_env("two-block")
    rng = np.random.default_rng(0)
    obs, _ = env.reset(0)
    pngs, actions, states = [encode_png(obs)], [], [env.get_state()]
    for _ in range(steps):
        obs, _, _, _, info = env.step(env.sample_action(rng))
        pngs.append(encode_png(obs))
        actions.append(np.asarray(info["action"]))
        states.append(env.get_state())
    env.close()
    return pngs, actions, states


def _bare_episode(path: Path, msgs: list[tuple[str, int, bytes]], flush_every: int,
                  compression: str, fsync: bool) -> None:
    from mcap.writer import Writer

    partial = path.with_name(path.name + ".partial")
    with open(partial, "xb") as stream:
        w = Writer(stream, chunk_size=1 << 30, compression=COMPRESSION[compression])
        w.start(profile="ros2", library="bare")
        types = {TOPIC_IMAGE: IMAGE_TYPE, TOPIC_ACTION: ACTION_TYPE, TOPIC_STATE: STATE_TYPE}
        chans = {}
        for topic, msgtype in types.items():
            sid = w.register_schema(msgtype, "ros2msg", schema_text(msgtype))
            chans[topic] = w.register_channel(topic, "cdr", sid)
        last = 0
        for topic, step, data in msgs:
            t = time.time_ns()
            w.add_message(chans[topic], t, data, t, step)
            if step - last >= flush_every:
                w.flush()
                last = step
        w.finish()
        if fsync:
            stream.flush()
            os.fsync(stream.fileno())
    if fsync:
        publish(partial, path)
    else:
        os.rename(partial, path)


def bench_writer(episodes: int = 300, flush_every: int = 8, compression: str = "lz4",
                 repeats: int = 5) -> dict[str, Any]:
    """Throughput of our writers vs the bare mcap writer on the same pre-encoded bytes.

    ``episode_writer`` is :class:`EpisodeWriter` given PNG bytes (``encoded_image``) and the
    action/state vectors, which it encodes itself (its API takes vectors, not CDR);
    ``container`` is our container layer (:class:`McapFile`) given exactly the bare writer's
    pre-encoded CDR bytes. All write one file per episode, a chunk per ``flush_every``
    steps, fsync and publish with the no-overwrite link; then again with fsync disabled.
    """
    pngs, actions, states = _episode_payload()
    steps = len(actions)
    cdr = []  # the bytes our writer produces, pre-encoded
    for t in range(steps + 1):
        cdr.append((TOPIC_IMAGE, t, encode_image_msg(pngs[t], 0)))
        cdr.append((TOPIC_STATE, t, encode_msg(STATE_TYPE, step=t, data=states[t])))
        if t < steps:
            cdr.append((TOPIC_ACTION, t, encode_msg(ACTION_TYPE, step=t, data=actions[t])))
    payload = sum(len(d) for _, _, d in cdr)
    types = {TOPIC_IMAGE: IMAGE_TYPE, TOPIC_ACTION: ACTION_TYPE, TOPIC_STATE: STATE_TYPE}
    facts_kw: dict[str, Any] = {"stream": "labelled", "domain": "two-block", "source": "bench",
                                "action_names": ("block", "dx_m", "dy_m"),
                                "state_names": ("a", "b", "c", "d")}

    def episode_writer(folder: Path) -> None:
        for e in range(episodes):
            w = EpisodeWriter(folder, EpisodeFacts(episode_id=f"o{e}", **facts_kw),
                              flush_every=flush_every, compression=compression).open()
            for t in range(steps + 1):
                w.encoded_image(t, pngs[t])
                w.state(t, states[t])
                if t < steps:
                    w.action(t, actions[t])
            w.finish()

    def container(folder: Path) -> None:
        for e in range(episodes):
            f = McapFile(folder / f"c{e}.mcap", compression=compression)
            chans = {t: f.channel(t, m, schema_text(m)) for t, m in types.items()}
            last = 0
            for topic, step, data in cdr:
                now = time.time_ns()
                f.message(chans[topic], data, now, step)
                if step - last >= flush_every:
                    f.flush()
                    last = step
            f.close()

    def bare(folder: Path) -> None:
        for e in range(episodes):
            _bare_episode(folder / f"b{e}.mcap", cdr, flush_every, compression, True)

    fns = {"episode_writer": episode_writer, "container": container, "bare": bare}
    n_msgs = episodes * len(cdr)
    out: dict[str, Any] = {"episodes": episodes, "messages": n_msgs,
                           "payload_mb": episodes * payload / 1e6}
    for disk in (True, False):
        times: dict[str, list[float]] = {k: [] for k in fns}
        with _fsync(disk):
            for _ in range(repeats):  # interleaved: load on the machine hits all alike
                for name, fn in fns.items():
                    folder = Path(tempfile.mkdtemp())
                    t0 = time.perf_counter()
                    fn(folder)
                    times[name].append(time.perf_counter() - t0)
                    shutil.rmtree(folder)
        tag = "fsync" if disk else "no_fsync"
        best = {k: min(v) for k, v in times.items()}
        for k, sec in best.items():
            out[f"{k}_{tag}_msgs_per_s"] = n_msgs / sec
            out[f"{k}_{tag}_mb_per_s"] = episodes * payload / 1e6 / sec
        out[f"ratio_episode_writer_{tag}"] = best["bare"] / best["episode_writer"]
        out[f"ratio_container_{tag}"] = best["bare"] / best["container"]
    return out


# --- (c) throughput per domain ----------------------------------------------------------------

def bench_domains(episodes: dict[str, int]) -> list[dict[str, Any]]:
    """Recording throughput (one worker) and bytes per frame, per domain and policy."""
    rows = []
    for domain, n in episodes.items():
        for policy in ("random-poke", "human"):
            spec = _spec(domain, policy, episodes=n, steps=DOMAIN_STEPS[domain])
            folder = Path(tempfile.mkdtemp())
            try:
                s = record(spec, folder, progress=False)
            finally:
                shutil.rmtree(folder)
            rows.append({"domain": domain, "policy": policy, "episodes": s.episodes,
                         "transitions": s.transitions, "seconds": s.seconds,
                         "transitions_per_s": s.transitions_per_s,
                         "bytes_per_frame": s.size_bytes / s.frames})
    return rows


# --- (d) 30k two-block transitions, 2 workers -------------------------------------------------

def bench_paper_two_block(workers: int = 2) -> dict[str, Any]:
    """The shipped two-block specs (2k labelled + 28k observation) into one folder."""
    folder = Path(tempfile.mkdtemp())
    try:
        t0 = time.perf_counter()
        runs = [record(load_spec(ROOT / "recorders" / f"two-block-{p}.toml"), folder,
                       workers=workers, progress=False) for p in ("random-poke", "human")]
        seconds = time.perf_counter() - t0
    finally:
        shutil.rmtree(folder)
    transitions = sum(r.transitions for r in runs)
    return {"workers": workers, "episodes": sum(r.episodes for r in runs),
            "transitions": transitions, "seconds": seconds,
            "transitions_per_s": transitions / seconds,
            "bytes": sum(r.size_bytes for r in runs), "target_s": 90,
            "ok": seconds <= 90}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip (d), the 30k-transition run")
    parser.add_argument("--json", action="store_true", help="also print one JSON line")
    parser.add_argument("--profile", action="store_true",
                        help="also break a logged step down (PNG, CDR, open/finish)")
    args = parser.parse_args()
    result: dict[str, Any] = {"cpu_count": os.cpu_count()}

    print("(a) logging overhead = time(sim + render + log) / time(sim + render), target <= 1.15")
    print(f"    {'domain':<12} {'renderer':<9} {'sim ms/step':>11} {'+log ms/step':>12} "
          f"{'log ms/step':>11} {'overhead':>8} {'(no fsync)':>10}")
    rows_a = []
    for domain, renderer, n in (("two-block", "numpy", 100), ("two-block", "pybullet", 30),
                                ("block-wall", "numpy", 100), ("block-wall", "pybullet", 30),
                                ("rope-static", "numpy", 4), ("rope-moving", "numpy", 4)):
        r = bench_overhead(domain, renderer, n, repeats=5 if n < 10 else 3)
        rows_a.append(r)
        print(f"    {domain:<12} {renderer:<9} {r['sim_ms_per_step']:>11.3f} "
              f"{r['sim_log_ms_per_step']:>12.3f} {r['log_ms_per_step']:>11.3f} "
              f"{r['overhead']:>8.2f} {r['overhead_no_fsync']:>10.2f}")
    result["overhead"] = rows_a
    if args.profile:
        prof = profile_logging()
        result["profile"] = prof
        print("    profile of logging a two-block step: " +
              ", ".join(f"{k} {v:.1f}" for k, v in prof.items()))

    print("\n(b) our writers vs bare mcap.writer.Writer, same bytes, chunk per 8 steps, lz4, "
          "a file per episode; target >= 0.7x")
    b = bench_writer()
    result["writer"] = b
    for tag, what in (("fsync", "fsync + publish (as recorded)"),
                      ("no_fsync", "fsync disabled (code only)")):
        print(f"    {what}:")
        for k in ("episode_writer", "container", "bare"):
            ratio = (f"{b[f'ratio_{k}_{tag}']:.2f}x bare" if k != "bare" else "")
            print(f"      {k:<15} {b[f'{k}_{tag}_msgs_per_s']:>9.0f} msgs/s "
                  f"{b[f'{k}_{tag}_mb_per_s']:>6.1f} MB/s  {ratio}")

    print("\n(c) recording throughput, one worker")
    print(f"    {'domain':<12} {'policy':<12} {'transitions/s':>13} {'bytes/frame':>11}")
    rows_c = bench_domains({"two-block": 100, "block-wall": 100, "rope-static": 3,
                            "rope-moving": 3})
    result["domains"] = rows_c
    for r in rows_c:
        print(f"    {r['domain']:<12} {r['policy']:<12} {r['transitions_per_s']:>13.0f} "
              f"{r['bytes_per_frame']:>11.0f}")

    if not args.quick:
        print("\n(d) 30k two-block transitions (2k labelled + 28k observation), 2 workers, "
              "target <= 90 s")
        d = bench_paper_two_block()
        result["paper_two_block"] = d
        print(f"    {d['transitions']} transitions in {d['seconds']:.1f} s = "
              f"{d['transitions_per_s']:.0f}/s, {d['bytes'] / 2**20:.1f} MiB "
              f"({'ok' if d['ok'] else 'MISSED'})")
    if args.json:
        print(json.dumps(result, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
