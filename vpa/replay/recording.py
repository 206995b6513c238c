"""A replay: episodes and datasets → one Rerun recording (a ``.rrd`` file, the viewer, or both).

    result = replay(ReplayConfig(paths=("datasets/rope",), save=Path("rope.rrd")))

Why one recording with a subtree per episode (``/episodes/<stream>/<id>/``) rather than one
recording per episode: the viewer shows one recording at a time, so executions could not be
compared side by side, and plots could not overlay several episodes. In one recording every
episode shares the ``step`` timeline (episodes and executions align step by step) and the
``log_time`` timeline (the wall clock: a dataset's episodes play one after another, as they
were recorded); the entity path says which stream each belongs to, and the blueprint gives
each its own tab.

Outputs: ``save`` writes the file (through a temporary name in the same folder, renamed when
complete, so a failed replay never leaves a file that looks finished; an existing file is
replaced: a replay is a projection, rebuilt at will). ``spawn`` alone streams to a spawned
viewer; with ``save`` the file is written first and then opened in a viewer, so the file is
complete whatever happens to the viewer. One of the two is required: there is no silent
default location.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rerun as rr

from vpa.constants import STATUS_INCOMPLETE
from vpa.errors import LogReadError, ReplayError
from vpa.log.reader import EpisodeReader
from vpa.replay import layout as L
from vpa.replay.blueprint import DEFAULT_MAX_TABS, make_blueprint, tab_count
from vpa.replay.episodes import EpisodeSummary, log_episode
from vpa.replay.index import write_index
from vpa.replay.sources import Source, find_sources

RRD_SUFFIX = ".rrd"


@dataclass(frozen=True)
class ReplayConfig:
    """What to replay and where to.

    Attributes:
        paths: episode files and dataset folders, replayed in this order.
        save: write the recording to this ``.rrd`` file (replaced if it exists).
        spawn: open the Rerun viewer (live when ``save`` is None, else on the saved file).
        episodes: only the episodes with these ids (file stems), in this order; () keeps all.
        max_tabs: at most this many episodes get a tab in the layout (all are recorded).
        name: the recording's name in the viewer ('' derives it from the paths).
    """

    paths: tuple[str | Path, ...]
    save: Path | None = None
    spawn: bool = False
    episodes: tuple[str, ...] = ()
    max_tabs: int = DEFAULT_MAX_TABS
    name: str = ""

    def __post_init__(self) -> None:
        problems = []
        if self.save is None and not self.spawn:
            problems.append("nowhere to replay to: give --save OUT.rrd, --spawn, or both")
        if self.save is not None and Path(self.save).suffix != RRD_SUFFIX:
            problems.append(f"--save {self.save}: the file must end in {RRD_SUFFIX}")
        if self.save is not None and not Path(self.save).parent.is_dir():
            problems.append(f"--save {self.save}: folder {Path(self.save).parent} does not exist")
        if self.max_tabs < 1:
            problems.append(f"max_tabs must be >= 1, got {self.max_tabs}")
        if any(not e or "," in e for e in self.episodes):
            problems.append(f"episode ids {list(self.episodes)!r} must be non-empty, no commas")
        if problems:
            raise ReplayError("; ".join(problems))

    @property
    def recording_name(self) -> str:
        """The name shown in the viewer."""
        return self.name or "vpa replay: " + ", ".join(Path(p).name for p in self.paths)


@dataclass(frozen=True)
class ReplayResult:
    """What a replay produced.

    Attributes:
        output: the ``.rrd`` written (None when only spawned).
        spawned: a viewer was opened.
        recording_id: the Rerun recording id.
        episodes: one summary per replayed episode, in order.
        warnings: everything that was skipped or odd (each also passed to ``on_warning``).
        tabs: how many episodes got a tab in the layout.
        seconds: wall time.
    """

    output: Path | None
    spawned: bool
    recording_id: str
    episodes: tuple[EpisodeSummary, ...]
    warnings: tuple[str, ...] = field(default_factory=tuple)
    tabs: int = 0
    seconds: float = 0.0

    @property
    def frames(self) -> int:
        """Observation frames sent, over all episodes."""
        return sum(ep.frames for ep in self.episodes)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return {"output": str(self.output) if self.output else None, "spawned": self.spawned,
                "recording_id": self.recording_id, "application_id": L.APPLICATION_ID,
                "timelines": list(L.TIMELINES), "tabs": self.tabs, "frames": self.frames,
                "seconds": round(self.seconds, 3),
                "episodes": [ep.to_json() for ep in self.episodes],
                "warnings": list(self.warnings)}


def open_viewer(path: Path) -> None:
    """Open the Rerun viewer (the one installed with rerun-sdk) on a saved file, detached."""
    try:
        subprocess.Popen([sys.executable, "-m", "rerun_cli", str(path)],
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         start_new_session=True)
    except OSError as exc:
        raise ReplayError(f"cannot start the Rerun viewer ({exc}); {path} is saved, open it "
                          f"with `rerun {path}`") from exc


def _open(source: Source) -> tuple[EpisodeReader, list[str]]:
    """Open one episode; a named file may be unfinished (replayed with a warning)."""
    notes = []
    reader = EpisodeReader(source.path, allow_partial=source.named)
    if source.is_partial or reader.truncated or reader.status == STATUS_INCOMPLETE:
        what = (".partial" if source.is_partial else "cut short" if reader.truncated
                else "no status record")
        notes.append(f"unfinished recording ({what}): replaying the "
                     f"{sum(reader.topics.values())} complete messages; `vpa recover` makes it "
                     "an episode")
    return reader, notes


def _start(rec: rr.RecordingStream, tmp: Path | None) -> None:
    try:
        if tmp is not None:
            rec.save(tmp)
        else:
            rec.spawn()
    except (RuntimeError, OSError) as exc:
        where = f"write {tmp}" if tmp is not None else "spawn the Rerun viewer"
        raise ReplayError(f"cannot {where}: {exc}") from exc


def _finish(rec: rr.RecordingStream, spawned_live: bool) -> None:
    try:
        rec.flush()
    except RuntimeError as exc:
        if spawned_live:
            raise ReplayError(f"the Rerun viewer did not take the data ({exc}); is there a "
                              "display? Use --save OUT.rrd and open it later with "
                              "`rerun OUT.rrd`") from exc
        raise ReplayError(f"writing the recording failed: {exc}") from exc
    finally:
        rec.disconnect()


def replay(cfg: ReplayConfig, *, on_warning: Callable[[str], None] | None = None,
           progress: Callable[[Sequence[Source]], Any] | None = None) -> ReplayResult:
    """Replay episodes and datasets into one Rerun recording.

    Args:
        cfg: what and where.
        on_warning: called with each warning as it happens (the command prints to stderr).
        progress: wraps the list of sources for iteration (e.g. ``tqdm``); None for none.

    Returns:
        What was sent where.

    Raises:
        ReplayError: a path is missing, nothing is replayable, a named file is not a vpa
            episode, or the output cannot be written.
    """
    t0 = time.perf_counter()
    warnings: list[str] = []
    repeats: dict[str, int] = {}  # per-episode warning text -> times seen after the first

    def warn(text: str) -> None:
        warnings.append(text)
        if on_warning is not None:
            on_warning(text)

    def warn_episode(path: Path, text: str) -> None:
        # A dataset tends to repeat the same warning for every episode: say it once, count.
        if text in repeats:
            repeats[text] += 1
        else:
            repeats[text] = 0
            warn(f"{path}: {text}")

    sources, found_warnings = find_sources(cfg.paths, cfg.episodes)
    for w in found_warnings:
        warn(w)
    recording_id = str(uuid.uuid4())
    rec = rr.RecordingStream(L.APPLICATION_ID, recording_id=recording_id)
    save = Path(cfg.save) if cfg.save is not None else None
    tmp = save.with_name(f".{save.name}.{os.getpid()}.tmp") if save is not None else None
    summaries: list[EpisodeSummary] = []
    colours: dict[str, tuple[int, int, int]] = {}
    tabs = 0
    try:
        _start(rec, tmp)
        rec.send_recording_name(cfg.recording_name)
        seen: dict[str, str] = {}
        for source in progress(sources) if progress is not None else sources:
            try:
                reader, notes = _open(source)
            except LogReadError as exc:
                if source.named:
                    raise ReplayError(str(exc)) from exc
                warn(f"skipped {exc}")
                continue
            root = L.episode_root(reader.facts.stream, reader.facts.episode_id)
            if root in seen:
                warn(f"{source.path}: skipped, episode {reader.facts.episode_id!r} "
                     f"({reader.facts.stream}) is already replayed from {seen[root]}")
                continue
            seen[root] = str(source.path)
            try:
                summary = log_episode(rec, reader, notes, colours)
            except LogReadError as exc:
                if source.named:
                    raise ReplayError(f"{source.path}: {exc}") from exc
                warn(f"skipped {source.path}: {exc}")
                continue
            for w in summary.warnings:
                warn_episode(source.path, w)
            summaries.append(summary)
            del reader
        for text, n in repeats.items():
            if n:
                warn(f"{n} more episode(s): {text}")
        if not summaries:
            raise ReplayError("nothing to replay: " + "; ".join(warnings))
        tabs = tab_count(summaries, cfg.max_tabs)
        if tabs < len(summaries):
            warn(f"the layout shows {tabs} of {len(summaries)} episodes; all are in the "
                 "recording (entity tree /episodes); pick a few with --episodes or raise "
                 "--max-tabs")
        write_index(rec, tuple(summaries), cfg.max_tabs)
        rec.send_blueprint(make_blueprint(summaries, cfg.max_tabs), make_active=True,
                           make_default=True)
        _finish(rec, spawned_live=save is None)
        if save is not None and tmp is not None:
            os.replace(tmp, save)
    except BaseException:
        with contextlib.suppress(Exception):
            rec.disconnect()
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise
    if cfg.spawn and save is not None:
        open_viewer(save)
    return ReplayResult(output=save, spawned=cfg.spawn, recording_id=recording_id,
                        episodes=tuple(summaries), warnings=tuple(warnings), tabs=tabs,
                        seconds=time.perf_counter() - t0)
