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

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vpa.constants import EPISODE_SUFFIX, PARTIAL_SUFFIX
from vpa.errors import LogWriteError
from vpa.log.dataset import move_aside
from vpa.log.remote import is_uri, local_path, open_dataset
from vpa.parallel import Backend, progress_bar
from vpa.record.episode import (
    EpisodeResult,
    episode_id,
    indices_present,
    parse_episode_id,
    record_episode,
)
from vpa.record.spec import RecorderSpec, check_env
from vpa.record.summary import RecordSummary

ABORTED_DIR = "aborted"

_ENVS: dict[str, Any] = {}  # per worker process: one environment per spec, reused


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to record: the spec, the dataset folder, the index."""

    spec: RecorderSpec
    folder: str
    index: int


def record_task(task: EpisodeTask, attempt: int) -> EpisodeResult | None:
    """Record one episode (runs on a worker); None when another recorder holds its index.

    Into a URI (:mod:`vpa.log.remote`) the episode is recorded in the dataset's local cache
    directory and published by one upload that never overwrites.
    """
    from vpa.record.policies import make_policy

    spec = task.spec
    env = _ENVS.get(spec.sha256)
    if env is None:
        env = _ENVS[spec.sha256] = check_env(spec)
    remote = open_dataset(task.folder) if is_uri(task.folder) else None
    folder = remote.cache if remote is not None else local_path(task.folder)
    folder.mkdir(parents=True, exist_ok=True)
    eid = episode_id(spec.domain, spec.stream, spec.seed, task.index)
    final = folder / f"{eid}{EPISODE_SUFFIX}"
    if remote is None:
        if attempt > 0 and final.exists():  # the dead attempt published it: this task's
            return _published(spec, task.index, eid, str(final), final.stat().st_size)
        if attempt > 0:
            set_aside_partial(folder, eid)
        return record_episode(env, make_policy(spec.policy), spec, folder, task.index)
    where = f"{remote.uri}/{final.name}"
    if remote.exists(final.name):  # a dead attempt's upload, or another recorder's
        return _published(spec, task.index, eid, where, 0) if attempt > 0 else None
    if final.is_file():  # finished here by a killed attempt or run, never uploaded
        result: EpisodeResult | None = _published(spec, task.index, eid, str(final),
                                                  final.stat().st_size)
    else:
        if attempt > 0:
            set_aside_partial(folder, eid)
        result = record_episode(env, make_policy(spec.policy), spec, folder, task.index)
    if result is None:
        return None
    try:
        remote.publish(final)
    except FileExistsError:  # another recorder of this very episode (same content) was first
        if attempt == 0:
            return None
    return dataclasses.replace(result, path=where)


def _published(spec: RecorderSpec, index: int, eid: str, path: str,
               size: int) -> EpisodeResult:
    steps = spec.steps_per_episode
    return EpisodeResult(episode_id=eid, index=index, path=path, transitions=steps,
                         frames=steps + 1, size_bytes=size, seconds=0.0)


def set_aside_partial(folder: Path, eid: str) -> Path | None:
    """Move ``<eid>.mcap.partial`` (a dead attempt's) into ``folder/aborted/``; its new path."""
    partial = folder / f"{eid}{PARTIAL_SUFFIX}"
    return move_aside(partial, folder / ABORTED_DIR) if partial.exists() else None


def record_on(backend: Backend, spec: RecorderSpec, folder: str | Path, *,
              progress: bool | None = None,
              on_episode: Callable[[EpisodeResult], None] | None = None,
              add: bool = False) -> RecordSummary:
    """Record the missing episodes ``0 .. spec.episodes-1`` (or, with ``add``,
    ``spec.episodes`` more after the highest index) into ``folder``, one backend task each.

    Args:
        backend: where the tasks run.
        spec: the recorder spec.
        folder: the dataset folder (created if missing).
        progress: show the job's bar on stderr (None: only on a terminal).
        on_episode: called with every finished episode, in completion order.
        add: record new episodes after the highest index present (``vpa record --add``).

    Returns:
        The summary (``cluster`` names where it ran). Ctrl-C returns it with ``interrupted``
        set; the episodes in flight stay ``.partial``.

    Raises:
        SpecError: the spec's environment parameters are invalid.
        LogWriteError: the folder cannot be written.
        VpaError: a task failed (its error), or its worker died too often.
    """
    remote = open_dataset(str(folder)) if is_uri(folder) else None
    out = remote.cache if remote is not None else local_path(folder)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogWriteError(f"{out}: cannot create the dataset folder ({exc})") from exc
    t0 = time.perf_counter()
    check_env(spec).close()  # fail early, in this process, on bad parameters
    key = (spec.domain, spec.stream, spec.seed)
    taken = set(indices_present(out, *key))
    finished = set(indices_present(out, *key, finished_only=True))
    if remote is not None:  # the bucket's episodes count too (it never holds partials)
        ids = [parse_episode_id(n[:-len(EPISODE_SUFFIX)]) for n in remote.listing()]
        in_bucket = {p[3] for p in ids if p is not None and p[:3] == key}
        taken |= in_bucket
        finished |= in_bucket
    # The local recorder's rule: episodes 0..N-1 that are missing, or N more after the last.
    skipped: tuple[str, ...] = ()
    if add:
        first = max(taken, default=-1) + 1
        todo = list(range(first, first + spec.episodes))
        present = 0
    else:
        todo = [i for i in range(spec.episodes) if i not in taken]
        present = sum(1 for i in finished if i < spec.episodes)
        skipped = tuple(episode_id(*key, i) for i in sorted(taken - finished)
                        if i < spec.episodes)
    where = str(folder) if remote is not None else str(out)
    done: list[EpisodeResult] = []
    interrupted = False
    with progress_bar(len(todo), spec.name, "ep", progress) as bar:
        try:
            while todo:
                tasks = [EpisodeTask(spec, where, i) for i in todo]
                # An index taken by another recorder meanwhile: with --add, the next free one.
                nxt = max(todo) + 1
                todo = []
                for _, result in backend.map(record_task, tasks):
                    if result is None:
                        if add:
                            todo.append(nxt)
                            nxt += 1
                        continue
                    done.append(result)
                    bar.update(1)
                    if on_episode is not None:
                        on_episode(result)
        except KeyboardInterrupt:
            interrupted = True
    done.sort(key=lambda r: r.index)
    return RecordSummary(
        spec=spec.name, folder=where, domain=spec.domain, stream=spec.stream,
        seed=spec.seed, requested=spec.episodes, episodes=len(done),
        transitions=sum(r.transitions for r in done), frames=sum(r.frames for r in done),
        size_bytes=sum(r.size_bytes for r in done), seconds=time.perf_counter() - t0,
        workers=backend.slots(), interrupted=interrupted,
        episode_ids=tuple(r.episode_id for r in done), cluster=backend.describe(),
        present=present, skipped_partials=skipped)
