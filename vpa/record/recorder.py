"""Run a recorder spec: episodes recorded by one or more worker processes into a folder.

    spec = load_spec("recorders/block-wall-random-poke.toml")
    summary = record(spec, "datasets/block-wall", workers=2)
    summary.episodes, summary.transitions, summary.transitions_per_s

A spec (and seed) names episodes ``0 .. episodes-1``; a run records the ones the folder does
not hold yet, so a rerun of a killed recording finishes it instead of adding a full count. An
index left as a ``.partial`` (a recorder died there, or another one is recording it) is
skipped and named in the summary (``vpa recover`` turns it into an episode). ``add=True``
records ``episodes`` new ones after the highest index present instead. Workers pull indices
from one shared list or counter; an index another recorder has claimed is skipped.
``workers=1`` records in this process (no start-up cost); more workers are ``spawn``-ed
processes, each with its own pybullet client. Stopping (Ctrl-C, SIGTERM, a
killed parent) leaves finished episodes and at most one ``.partial`` per worker.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import signal
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vpa import errors
from vpa.errors import LogWriteError, VpaError
from vpa.log.remote import is_uri
from vpa.record.episode import (
    EpisodeResult,
    Stopped,
    episode_id,
    indices_present,
    next_index,
    record_episode,
    signals_deferred,
)
from vpa.record.spec import RecorderSpec, check_env
from vpa.record.summary import RecordSummary

if TYPE_CHECKING:
    from vpa.parallel import Backend

_POLL_S = 0.2
_STOP_GRACE_S = 3.0  # a stopped worker aborts its episode within one step


@dataclass
class _Claims:
    """Hands out episode indices until the quota is met (in one process)."""

    next: int
    remaining: int

    def claim(self) -> int | None:
        if self.remaining <= 0:
            return None
        self.remaining -= 1
        self.next += 1
        return self.next - 1

    def release(self) -> None:
        self.remaining += 1


@dataclass
class _ListClaims:
    """Hands out the indices of a list, once each (in one process)."""

    todo: list[int]
    pos: int = 0

    def claim(self) -> int | None:
        if self.pos >= len(self.todo):
            return None
        self.pos += 1
        return self.todo[self.pos - 1]

    def release(self) -> None:  # another recorder recorded that index: it is not missing
        pass


class _SharedListClaims:
    """The same over processes: the list and a position behind one lock."""

    def __init__(self, ctx: Any, todo: list[int]) -> None:
        self.lock = ctx.Lock()
        self.todo = ctx.Array("q", todo, lock=False)
        self.pos_v = ctx.Value("q", 0, lock=False)

    def claim(self) -> int | None:
        with self.lock:
            if self.pos_v.value >= len(self.todo):
                return None
            self.pos_v.value += 1
            return int(self.todo[self.pos_v.value - 1])

    def release(self) -> None:
        pass


class _SharedClaims:
    """The same over processes: two shared integers behind one lock."""

    def __init__(self, ctx: Any, start: int, quota: int) -> None:
        self.lock = ctx.Lock()
        self.next_v = ctx.Value("q", start, lock=False)
        self.remaining_v = ctx.Value("q", quota, lock=False)

    def claim(self) -> int | None:
        with self.lock:
            if self.remaining_v.value <= 0:
                return None
            self.remaining_v.value -= 1
            self.next_v.value += 1
            return int(self.next_v.value - 1)

    def release(self) -> None:
        with self.lock:
            self.remaining_v.value += 1


_AnyClaims = _Claims | _SharedClaims | _ListClaims | _SharedListClaims


def _work(env: Any, spec: RecorderSpec, folder: Path, claims: _AnyClaims,
          report: Callable[[EpisodeResult], None], check: Callable[[], None]) -> None:
    from vpa.record.policies import make_policy

    policy = make_policy(spec.policy)
    while (index := claims.claim()) is not None:
        result = record_episode(env, policy, spec, folder, index, check=check, report=report)
        if result is None:  # taken by another recorder
            claims.release()


def _raise_stop(signum: int, frame: Any) -> None:
    raise Stopped(f"signal {signum}")


def _worker_main(spec: RecorderSpec, folder: str, claims: _AnyClaims, results: Any,
                 parent_pid: int) -> None:
    """Entry point of a worker process: record until the quota is met, report each episode."""
    signal.signal(signal.SIGTERM, _raise_stop)
    # Ctrl-C reaches the whole process group; the parent decides and terminates us.
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def check() -> None:
        if os.getppid() != parent_pid:
            raise Stopped("the recorder process is gone")

    try:
        env = check_env(spec)
        try:
            _work(env, spec, Path(folder), claims, lambda r: results.put(("done", r)), check)
        finally:
            env.close()
    except Stopped as exc:
        results.put(("stopped", str(exc)))
    except VpaError as exc:
        results.put(("error", (type(exc).__name__, str(exc))))
    except BaseException as exc:
        results.put(("error", ("VpaError", f"worker crashed: {exc!r}\n"
                                            f"{traceback.format_exc()}")))
    results.put(("exit", None))  # after "stopped"/"error" too: every worker ends with one


def _reraise(kind: str, message: str) -> None:
    cls = getattr(errors, kind, VpaError)
    if not (isinstance(cls, type) and issubclass(cls, VpaError)):
        cls = VpaError
    raise cls(message)


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """In the main thread: SIGTERM stops the run the way Ctrl-C does (partials aborted)."""
    try:
        old = signal.signal(signal.SIGTERM, _raise_stop)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def record(spec: RecorderSpec, folder: str | Path, *, workers: int = 1,
           progress: bool | None = None,
           on_episode: Callable[[EpisodeResult], None] | None = None,
           backend: Backend | None = None, add: bool = False) -> RecordSummary:
    """Record the episodes ``0 .. spec.episodes-1`` of ``spec`` that ``folder`` lacks.

    Args:
        spec: the recorder spec (apply ``--episodes``/``--seed`` with ``with_overrides``).
        folder: the dataset folder (created if missing).
        workers: worker processes; 1 records in this process.
        progress: show a tqdm bar on stderr (None: only on a terminal).
        on_episode: called with every finished episode (in this process).
        backend: run one task per episode there instead (e.g. Ray; ``workers`` is then
            unused; see :mod:`vpa.record.distributed`). A ``folder`` on object storage
            (``s3://...``, :mod:`vpa.log.remote`) is recorded that way too.
        add: record ``spec.episodes`` new episodes after the highest index present instead.

    Returns:
        The summary. A run stopped by Ctrl-C/SIGTERM returns it with ``interrupted`` set
        (finished episodes stay, the episode in progress stays a ``.partial``).

    Raises:
        SpecError: the spec's environment parameters are invalid.
        LogWriteError: the folder cannot be written.
        VpaError: a worker failed (its error, re-raised).
    """
    from tqdm import tqdm

    if backend is not None:
        from vpa.record.distributed import record_on

        return record_on(backend, spec, folder, progress=progress, on_episode=on_episode,
                         add=add)
    if is_uri(folder):  # object storage: one task per episode, each uploaded when finished
        from vpa.parallel import make_backend
        from vpa.record.distributed import record_on

        with make_backend(workers=max(1, workers)) as local:
            return record_on(local, spec, folder, progress=progress, on_episode=on_episode,
                             add=add)
    if workers < 1:
        raise errors.SpecError(f"--workers {workers}: must be >= 1")
    most = 4 * (os.cpu_count() or 1)  # one pybullet process each: more only thrashes
    if workers > most:
        raise errors.SpecError(f"--workers {workers}: at most {most} (4 per CPU core) on this "
                               "machine")
    out = Path(folder)
    t0 = time.perf_counter()
    env = check_env(spec)  # fail early, in this process, on bad parameters: before any folder
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        env.close()
        raise LogWriteError(f"{out}: cannot create the dataset folder ({exc})") from exc
    todo, present, skipped = _missing(out, spec, add)
    done: list[EpisodeResult] = []
    bar = tqdm(total=len(todo) * spec.steps_per_episode, unit="tr", desc=spec.name, leave=False,
               disable=None if progress is None else not progress, dynamic_ncols=True)

    def report(result: EpisodeResult) -> None:
        done.append(result)
        bar.update(result.transitions)
        bar.set_postfix_str(f"{len(done)}/{spec.episodes} episodes")
        if on_episode is not None:
            on_episode(result)

    interrupted = False
    try:
        with _sigterm_as_interrupt():
            if workers == 1:
                claims: _AnyClaims = (_Claims(todo[0], len(todo)) if add and todo
                                      else _ListClaims(todo))
                try:
                    _work(env, spec, out, claims, report, lambda: None)
                finally:
                    env.close()
            else:
                env.close()
                _run_workers(spec, out, todo, add, workers, report)
    except (KeyboardInterrupt, Stopped):
        interrupted = True
    finally:
        bar.close()
    done.sort(key=lambda r: r.index)
    return RecordSummary(
        spec=spec.name, folder=str(out), domain=spec.domain, stream=spec.stream,
        seed=spec.seed, requested=spec.episodes, episodes=len(done),
        transitions=sum(r.transitions for r in done), frames=sum(r.frames for r in done),
        size_bytes=sum(r.size_bytes for r in done), seconds=time.perf_counter() - t0,
        workers=workers, interrupted=interrupted,
        episode_ids=tuple(r.episode_id for r in done), present=present,
        skipped_partials=skipped)


def _missing(out: Path, spec: RecorderSpec, add: bool) -> tuple[list[int], int, tuple[str, ...]]:
    """(indices to record, finished episodes already there, ids a partial holds)."""
    args = (out, spec.domain, spec.stream, spec.seed)
    if add:
        start = next_index(*args)
        return list(range(start, start + spec.episodes)), 0, ()
    taken = set(indices_present(*args))
    finished = set(indices_present(*args, finished_only=True))
    todo = [i for i in range(spec.episodes) if i not in taken]
    skipped = tuple(episode_id(spec.domain, spec.stream, spec.seed, i)
                    for i in sorted(taken - finished) if i < spec.episodes)
    return todo, sum(1 for i in finished if i < spec.episodes), skipped


def _run_workers(spec: RecorderSpec, out: Path, todo: list[int], add: bool, workers: int,
                 report: Callable[[EpisodeResult], None]) -> None:
    if not todo:
        return
    ctx = mp.get_context("spawn")
    claims: _AnyClaims = (_SharedClaims(ctx, todo[0], len(todo)) if add
                          else _SharedListClaims(ctx, todo))
    results = ctx.Queue()
    procs = [ctx.Process(target=_worker_main, name=f"vpa-record-{i}",
                         args=(spec, str(out), claims, results, os.getpid()), daemon=True)
             for i in range(min(workers, len(todo)))]
    for p in procs:
        p.start()
    running = len(procs)
    error: tuple[str, str] | None = None
    stopped = ""
    suspect = False
    try:
        while running:
            with signals_deferred():  # a result taken off the queue is always reported
                try:
                    kind, payload = results.get(timeout=_POLL_S)
                except queue.Empty:
                    kind, payload = "", None
                if kind == "done":
                    report(payload)
            if kind == "error":
                error = payload
                break
            if kind == "stopped":  # a worker was told to stop (SIGTERM): so is the run
                stopped = payload
                break
            if kind == "exit":
                running -= 1
            elif not kind:
                # Queue empty for a poll: a dead worker has nothing left in the pipe. Every
                # worker that ends normally says "exit"; more dead ones than that crashed.
                # Two polls in a row, so that an "exit" written just as a poll ended counts.
                dead = [p for p in procs if not p.is_alive()]
                suspect, was_suspect = len(dead) > len(procs) - running, suspect
                if suspect and was_suspect:
                    bad = next((p for p in dead if p.exitcode), dead[0])
                    error = ("VpaError", f"worker {bad.name} died (exit code {bad.exitcode}); "
                             "the episode it was recording stays .partial")
                    break
    finally:
        # On error or interrupt, stop the others (SIGTERM → their episode stays .partial).
        for p in procs:
            if p.is_alive() and (error is not None or stopped or running):
                p.terminate()
        for p in procs:
            p.join(timeout=_STOP_GRACE_S)
            if p.is_alive():  # stuck, e.g. on a queue lock a killed worker held: kill it
                p.kill()
                p.join(timeout=_STOP_GRACE_S)
        # Episodes finished while we were stopping still count.
        while True:
            try:
                kind, payload = results.get_nowait()
            except (queue.Empty, OSError, ValueError):
                break
            if kind == "done":
                report(payload)
        results.close()
    if error is not None:
        _reraise(*error)
    if stopped:
        raise Stopped(stopped)
