"""One recorded episode: reset, let the policy act, log everything, publish the file.

Episode ``i`` of a spec with seed ``S`` is named ``<domain>-<stream>-s<S>-e<i:05d>`` and seeded
from ``SeedSequence(S).spawn()[i]`` alone, so the same spec and seed give the same frames and
actions whichever worker records it, and in whichever order. The name doubles as a claim:
the episode writer creates ``<id>.mcap.partial`` exclusively and refuses an existing
``<id>.mcap``, so two recorders (or workers) can never record the same episode; the one that
finds an index taken moves on to the next. A rerun of a spec into the same folder records the
indices it lacks (see :mod:`vpa.record.recorder`); it never replaces.

Per episode, in step order::

    /event               step 0   kind "reset": seeds, episode index, environment params
    /observation/context step 0   obstacle-only image (domains with obstacles)
    /observation/image   steps 0..T
    /state               steps 0..T
    /action              steps 0..T-1 (labelled only; the action at t leads from t to t+1)
"""

from __future__ import annotations

import contextlib
import re
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vpa.constants import EPISODE_SUFFIX, PARTIAL_SUFFIX, STREAM_LABELLED, TOPIC_CONTEXT
from vpa.errors import LogWriteError
from vpa.log.metadata import EpisodeFacts
from vpa.log.writer import EpisodeWriter
from vpa.record.policies import Policy
from vpa.record.spec import RecorderSpec

SOURCE_SIM = "sim"
EVENT_RESET = "reset"

_ID = re.compile(r"^(?P<domain>.+)-(?P<stream>[a-z]+)-s(?P<seed>\d+)-e(?P<index>\d+)$")


class Stopped(BaseException):  # a control-flow signal, like KeyboardInterrupt
    """Raised inside an episode when the recorder must stop (its parent is gone, SIGTERM)."""


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT/SIGTERM until the block ends, then act on them (main thread only).

    Publishing an episode and reporting it happen together: a Ctrl-C between the two would
    leave a finished episode the summary does not count. Python-level handlers, not a
    signal mask: with the main thread masked the kernel hands the signal to another thread
    (OpenBLAS, OpenCV) and Python still raises in the main thread.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def hold(signum: int, frame: Any) -> None:
        pending.append(signum)

    old = {signum: signal.signal(signum, hold) for signum in _STOP_SIGNALS}
    try:
        yield
    finally:
        for signum, handler in old.items():
            signal.signal(signum, handler)
        for held in pending:
            handler = old[signal.Signals(held)]
            if callable(handler):
                handler(held, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(held)


def episode_id(domain: str, stream: str, seed: int, index: int) -> str:
    """The id (file stem) of episode ``index`` of a spec seed."""
    return f"{domain}-{stream}-s{seed}-e{index:05d}"


def parse_episode_id(stem: str) -> tuple[str, str, int, int] | None:
    """(domain, stream, seed, index) of a recorder episode id; None for other names."""
    m = _ID.match(stem)
    if m is None:
        return None
    return m["domain"], m["stream"], int(m["seed"]), int(m["index"])


def _stem(name: str) -> str | None:
    for suffix in (PARTIAL_SUFFIX, EPISODE_SUFFIX):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return None


def indices_present(folder: str | Path, domain: str, stream: str, seed: int,
                    *, finished_only: bool = False) -> list[int]:
    """Episode indices of (domain, stream, seed) in a folder, read from the file names.

    Args:
        folder: the dataset folder (missing → empty).
        domain, stream, seed: which recording.
        finished_only: count ``.mcap`` files only, not ``.partial`` ones.

    Returns:
        Sorted indices (a partial and its finished file count once).
    """
    p = Path(folder)
    if not p.is_dir():
        return []
    found = set()
    for q in p.iterdir():
        if finished_only and not q.name.endswith(EPISODE_SUFFIX):
            continue
        stem = _stem(q.name)
        parsed = parse_episode_id(stem) if stem else None
        if parsed and parsed[:3] == (domain, stream, seed):
            found.add(parsed[3])
    return sorted(found)


def next_index(folder: str | Path, domain: str, stream: str, seed: int) -> int:
    """The first index after every episode (finished or partial) of the recording."""
    present = indices_present(folder, domain, stream, seed)
    return present[-1] + 1 if present else 0


def episode_seeds(seed: int, index: int) -> tuple[int, np.random.Generator]:
    """(environment reset seed, policy generator) of episode ``index``.

    Both come from ``SeedSequence(seed).spawn()[index]`` (built directly with its spawn key),
    independent of every other episode.
    """
    env_ss, policy_ss = np.random.SeedSequence(seed, spawn_key=(index,)).spawn(2)
    reset_seed = int(env_ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))
    return reset_seed, np.random.default_rng(policy_ss)


@dataclass(frozen=True)
class EpisodeResult:
    """What one recorded episode produced.

    Attributes:
        episode_id: the id (file stem).
        index: the episode index within the spec seed.
        path: the finished ``.mcap`` file.
        transitions: transitions recorded (steps).
        frames: observation frames (transitions + 1).
        size_bytes: file size.
        seconds: wall time of the episode.
    """

    episode_id: str
    index: int
    path: str
    transitions: int
    frames: int
    size_bytes: int
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return asdict(self)


def _taken(path: Path) -> bool:
    """Whether episode file ``path`` is finished or being recorded (claimed) by anyone.

    The partial is looked at first: a recorder publishes by hard-linking the partial to its
    final name and only then removing the partial, so a partial seen gone means the final
    file exists by now. The other order can miss a publish that happens between the two
    looks (seen in CI: two recorders into one folder).
    """
    return path.with_name(path.name + ".partial").exists() or path.exists()


def record_episode(env: Any, policy: Policy, spec: RecorderSpec, folder: str | Path,
                   index: int, *, check: Callable[[], None] | None = None,
                   report: Callable[[EpisodeResult], None] | None = None
                   ) -> EpisodeResult | None:
    """Record episode ``index`` of ``spec`` into ``folder``.

    Args:
        env: the spec's environment (built once per worker, reset here).
        policy: the spec's policy.
        spec: the recorder spec (its seed, steps and flush interval are used).
        folder: the dataset folder (must exist).
        index: the episode index.
        check: called before every step; raise (e.g. :class:`Stopped`) to stop the episode,
            which then stays a ``.partial``.
        report: called with the result as soon as the file is published, with SIGINT and
            SIGTERM held until it returns (so a stop never loses track of a finished episode).

    Returns:
        The result, or None when the episode exists already (finished, or being recorded or
        left partial by another recorder): the caller moves on to another index.

    Raises:
        LogWriteError: the file cannot be written.
        SimError: the environment failed.
    """
    t0 = time.perf_counter()
    eid = episode_id(spec.domain, spec.stream, spec.seed, index)
    final = Path(folder) / f"{eid}{EPISODE_SUFFIX}"
    if _taken(final):
        return None
    reset_seed, rng = episode_seeds(spec.seed, index)
    obs, info = env.reset(reset_seed)
    params = info.get("params", env.params())
    labelled = spec.stream == STREAM_LABELLED
    facts = EpisodeFacts(
        episode_id=eid, stream=spec.stream, domain=spec.domain, source=SOURCE_SIM,
        spec_name=spec.name, spec_sha256=spec.sha256, seed=reset_seed, env_params=params,
        action_names=tuple(env.action_names) if labelled else (),
        state_names=tuple(env.state_names), image_shape=tuple(env.image_shape),
        extra={"spec_seed": spec.seed, "episode_index": index, "policy": spec.policy,
               "steps_per_episode": spec.steps_per_episode, "overrides": spec.overrides})
    writer = EpisodeWriter(folder, facts, spec_text=spec.text, flush_every=spec.flush_every,
                           compression=spec.compression)
    try:
        writer.open()
    except LogWriteError:
        if _taken(final):  # another recorder claimed it between our check and our open
            return None
        raise
    if final.exists():  # it published between our check and our exclusive create
        writer.abort()
        with contextlib.suppress(OSError):
            writer.path.with_name(writer.path.name + ".partial").unlink()
        return None
    steps = spec.steps_per_episode
    try:
        writer.event(0, EVENT_RESET, {"reset_seed": reset_seed, "spec_seed": spec.seed,
                                      "episode_index": index, "params": params})
        if env.has_context:
            ctx = env.context()
            if ctx is not None:
                writer.image(0, ctx, TOPIC_CONTEXT)
        state = info.get("state")
        for t in range(steps):
            if check is not None:
                check()
            writer.image(t, obs)
            writer.state(t, env.get_state() if state is None else state)
            obs, action = policy.advance(env, rng)
            state = None
            if labelled and action is not None:
                writer.action(t, action)
        writer.image(steps, obs)
        writer.state(steps, env.get_state())
        with signals_deferred():
            path = writer.finish()
            result = EpisodeResult(episode_id=eid, index=index, path=str(path),
                                   transitions=steps, frames=steps + 1,
                                   size_bytes=path.stat().st_size,
                                   seconds=time.perf_counter() - t0)
            if report is not None:
                report(result)
    except BaseException:
        writer.abort()
        raise
    return result
