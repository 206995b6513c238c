"""Recording as one task per episode, on any :mod:`vpa.parallel` backend (Ray, a pool).

    with make_backend(ray="local") as backend:
        summary = record(spec, "datasets/block-wall", backend=backend)

The driver picks the indices (after every episode already in the folder, as the local
recorder does) and submits one task per index; a task records exactly that episode, seeded
from its index alone, so ids, seeds and content equal the local recorder's. An index found
taken (another recorder claimed it) is replaced by the next free one. A task whose worker died
runs again (``attempt`` > 0): the dead attempt's ``.partial`` is moved into ``aborted/``
first (kept, never data), and an episode the dead attempt had published already counts as
the task's, so the episode is published and counted exactly once.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vpa.constants import EPISODE_SUFFIX, PARTIAL_SUFFIX
from vpa.errors import LogWriteError
from vpa.log.dataset import move_aside
from vpa.parallel import Backend, progress_bar
from vpa.record.episode import EpisodeResult, episode_id, next_index, record_episode
from vpa.record.recorder import RecordSummary
from vpa.record.spec import RecorderSpec, check_env

ABORTED_DIR = "aborted"

_ENVS: dict[str, Any] = {}  # per worker process: one environment per spec, reused


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to record: the spec, the dataset folder, the index."""

    spec: RecorderSpec
    folder: str
    index: int


def record_task(task: EpisodeTask, attempt: int) -> EpisodeResult | None:
    """Record one episode (runs on a worker); None when another recorder holds its index."""
    from vpa.record.policies import make_policy

    spec = task.spec
    env = _ENVS.get(spec.sha256)
    if env is None:
        env = _ENVS[spec.sha256] = check_env(spec)
    if attempt > 0:
        eid = episode_id(spec.domain, spec.stream, spec.seed, task.index)
        final = Path(task.folder) / f"{eid}{EPISODE_SUFFIX}"
        if final.exists():  # the dead attempt published it: it is this task's episode
            steps = spec.steps_per_episode
            return EpisodeResult(episode_id=eid, index=task.index, path=str(final),
                                 transitions=steps, frames=steps + 1,
                                 size_bytes=final.stat().st_size, seconds=0.0)
        set_aside_partial(Path(task.folder), eid)
    return record_episode(env, make_policy(spec.policy), spec, task.folder, task.index)


def set_aside_partial(folder: Path, eid: str) -> Path | None:
    """Move ``<eid>.mcap.partial`` (a dead attempt's) into ``folder/aborted/``; its new path."""
    partial = folder / f"{eid}{PARTIAL_SUFFIX}"
    return move_aside(partial, folder / ABORTED_DIR) if partial.exists() else None


def record_on(backend: Backend, spec: RecorderSpec, folder: str | Path, *,
              progress: bool | None = None,
              on_episode: Callable[[EpisodeResult], None] | None = None) -> RecordSummary:
    """Record ``spec.episodes`` new episodes into ``folder``, one backend task per episode.

    Args:
        backend: where the tasks run.
        spec: the recorder spec.
        folder: the dataset folder (created if missing).
        progress: show the job's bar on stderr (None: only on a terminal).
        on_episode: called with every finished episode, in completion order.

    Returns:
        The summary (``cluster`` names where it ran). Ctrl-C returns it with ``interrupted``
        set; the episodes in flight stay ``.partial``.

    Raises:
        SpecError: the spec's environment parameters are invalid.
        LogWriteError: the folder cannot be written.
        VpaError: a task failed (its error), or its worker died too often.
    """
    out = Path(folder)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogWriteError(f"{out}: cannot create the dataset folder ({exc})") from exc
    t0 = time.perf_counter()
    check_env(spec).close()  # fail early, in this process, on bad parameters
    nxt = next_index(out, spec.domain, spec.stream, spec.seed)
    done: list[EpisodeResult] = []
    interrupted = False
    with progress_bar(spec.episodes, spec.name, "ep", progress) as bar:
        try:
            while len(done) < spec.episodes:
                wanted = spec.episodes - len(done)
                tasks = [EpisodeTask(spec, str(out), i) for i in range(nxt, nxt + wanted)]
                nxt += wanted
                for _, result in backend.map(record_task, tasks):
                    if result is None:  # taken by another recorder: another index next round
                        continue
                    done.append(result)
                    bar.update(1)
                    if on_episode is not None:
                        on_episode(result)
        except KeyboardInterrupt:
            interrupted = True
    done.sort(key=lambda r: r.index)
    return RecordSummary(
        spec=spec.name, folder=str(out), domain=spec.domain, stream=spec.stream,
        seed=spec.seed, requested=spec.episodes, episodes=len(done),
        transitions=sum(r.transitions for r in done), frames=sum(r.frames for r in done),
        size_bytes=sum(r.size_bytes for r in done), seconds=time.perf_counter() - t0,
        workers=backend.slots(), interrupted=interrupted,
        episode_ids=tuple(r.episode_id for r in done), cluster=backend.describe())
