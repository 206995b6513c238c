"""The demo dataset: a small block-wall recording with both streams, made in seconds.

``vpa demo`` calls :func:`demo_dataset`; until planning exists that is all the demo does. A
later, fuller demo builds on it (record → train → plan → act → replay). A second run reuses
what exists: it counts the finished episodes recorded from the same spec text (by its
sha256) and records only what is missing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vpa.constants import STREAM_LABELLED, STREAM_OBSERVATION
from vpa.log.dataset import list_episodes
from vpa.log.reader import EpisodeReader
from vpa.record.recorder import RecordSummary, record
from vpa.record.spec import RecorderSpec, parse_spec

DEMO_FOLDER = Path("datasets") / "demo-block-wall"
"""Where ``vpa demo`` records by default (relative to the working directory)."""

_SPEC = """\
# The demo's {stream} stream: block-wall, {policy} ({what}).
description = "vpa demo: block-wall {stream} episodes"

[source]
domain = "block-wall"
image_size = 64

[policy]
name = "{policy}"

[record]
stream = "{stream}"
episodes = {episodes}
steps_per_episode = {steps}
seed = {seed}
flush_every = 8
compression = "lz4"
"""

_POLICY = {STREAM_LABELLED: ("random-poke", "robot pokes, actions recorded", 0),
           STREAM_OBSERVATION: ("human", "a hand moves the block, no actions", 1)}


def demo_spec(stream: str, steps: int, episodes: int = 10) -> RecorderSpec:
    """The demo's recorder spec of one stream (its text is attached to every episode).

    The text (and so its sha256, by which a rerun finds the episodes to reuse) depends on
    the stream and the steps; :func:`demo_dataset` asks for other counts as overrides.
    """
    policy, what, seed = _POLICY[stream]
    text = _SPEC.format(stream=stream, policy=policy, what=what, episodes=episodes,
                        steps=steps, seed=seed)
    return parse_spec(text, name=f"demo-block-wall-{policy}")


@dataclass(frozen=True)
class DemoSummary:
    """The demo dataset after :func:`demo_dataset`.

    Attributes:
        folder: the dataset folder.
        episodes: finished demo episodes by stream (all of them, reused ones included).
        transitions: transitions by stream.
        size_bytes: bytes of those episode files.
        recorded: the recorder runs this call made (empty when everything was reused).
        seconds: wall time of this call.
    """

    folder: str
    episodes: dict[str, int]
    transitions: dict[str, int]
    size_bytes: int
    seconds: float
    recorded: tuple[RecordSummary, ...] = field(default=())

    @property
    def reused(self) -> bool:
        """True when nothing had to be recorded."""
        return not any(r.episodes for r in self.recorded)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return {"folder": self.folder, "episodes": self.episodes,
                "transitions": self.transitions, "bytes": self.size_bytes,
                "seconds": round(self.seconds, 3), "reused": self.reused,
                "recorded": [r.to_dict() for r in self.recorded],
                "look": f"vpa info {self.folder}"}

    def lines(self) -> list[str]:
        """Human-readable summary."""
        what = "reused the existing" if self.reused else "recorded the"
        out = [f"vpa demo: {what} block-wall dataset in {self.folder} ({self.seconds:.1f} s)"]
        for stream in self.episodes:
            out.append(f"  {stream:<12} {self.episodes[stream]:>4} episodes "
                       f"{self.transitions[stream]:>6} transitions")
        out.append(f"  {self.size_bytes / 2**20:.2f} MiB on disk")
        out.append(f"look at it: vpa info {self.folder}")
        return out


def _finished(folder: Path, spec: RecorderSpec) -> list[EpisodeReader]:
    if not folder.is_dir():
        return []
    out = []
    for path in list_episodes(folder):
        if not path.name.startswith(f"{spec.domain}-{spec.stream}-"):
            continue
        reader = EpisodeReader(path)
        if reader.facts.spec_sha256 == spec.sha256:
            out.append(reader)
    return out


def demo_dataset(folder: str | Path = DEMO_FOLDER, *, labelled: int = 10,
                 observation: int = 10, steps: int = 20, workers: int = 1,
                 progress: bool | None = None) -> DemoSummary:
    """Make sure ``folder`` holds the demo's episodes of both streams; record what is missing.

    Args:
        folder: the dataset folder.
        labelled: random-poke episodes wanted.
        observation: human episodes wanted.
        steps: transitions per episode.
        workers: recorder worker processes.
        progress: tqdm bars (None: only on a terminal).

    Returns:
        The summary of the dataset's demo episodes.

    Raises:
        VpaError: recording failed, or an existing episode is unreadable.
    """
    import time

    t0 = time.perf_counter()
    out = Path(folder)
    runs = []
    episodes: dict[str, int] = {}
    transitions: dict[str, int] = {}
    size = 0
    for stream, wanted in ((STREAM_LABELLED, labelled), (STREAM_OBSERVATION, observation)):
        spec = demo_spec(stream, steps)
        have = len(_finished(out, spec))
        if wanted > have:
            summary = record(spec.with_overrides(episodes=wanted - have), out,
                             workers=workers, progress=progress, add=True)
            runs.append(summary)
            if summary.interrupted:
                raise KeyboardInterrupt
        readers = _finished(out, spec)
        episodes[stream] = len(readers)
        transitions[stream] = sum(max(r.steps - 1, 0) for r in readers)
        size += sum(r.size_bytes for r in readers)
    return DemoSummary(folder=str(out), episodes=episodes, transitions=transitions,
                       size_bytes=size, seconds=time.perf_counter() - t0, recorded=tuple(runs))
