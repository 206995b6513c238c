"""The replay's own index, kept in the recording: what each episode put there.

:func:`write_index` stores the :class:`EpisodeSummary` of every replayed episode (and the tab
limit) as a recording property (``/__properties/vpa_replay``), so that tools can rebuild the
same layout focused elsewhere (``tools/screenshot_replay.py`` opens a task at a step, an
execution's tab) from the ``.rrd`` alone; :func:`read_index` reads it back.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import rerun as rr

from vpa.errors import ReplayError
from vpa.replay.episodes import EpisodeSummary

PROPERTY = "vpa_replay"
FIELD = "index"


@dataclass(frozen=True)
class Index:
    """What a saved replay holds.

    Attributes:
        episodes: one summary per replayed episode, in replay order.
        max_tabs: the tab limit the layout was made with.
        recording_id: the recording's id.
    """

    episodes: tuple[EpisodeSummary, ...]
    max_tabs: int
    recording_id: str


def write_index(rec: rr.RecordingStream, episodes: tuple[EpisodeSummary, ...],
                max_tabs: int) -> None:
    """Store the index in the recording ``rec``."""
    blob = json.dumps({"max_tabs": max_tabs, "episodes": [ep.to_json() for ep in episodes]})
    rec.send_property(PROPERTY, rr.AnyValues(index=blob))  # FIELD


def _summary(d: dict[str, Any]) -> EpisodeSummary:
    known = {f.name for f in fields(EpisodeSummary)}
    values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v
                              for k, v in d.items() if k in known}
    return EpisodeSummary(**values)


def read_index(path: Path) -> Index:
    """The index of a saved replay.

    Raises:
        ReplayError: the file is not a recording written by ``vpa replay``.
    """
    from rerun.chunk import RrdReader

    try:
        reader = RrdReader(path)
        recordings = reader.recordings()
    except (OSError, ValueError, RuntimeError) as exc:
        raise ReplayError(f"{path}: not a readable .rrd ({exc})") from exc
    for store in recordings:
        for chunk in reader.stream(store=store):
            if not chunk.entity_path.endswith(f"/{PROPERTY}"):
                continue
            batch = chunk.to_record_batch()
            name = next((n for n in batch.schema.names if n.endswith(FIELD)), None)
            if name is None:
                continue
            value = batch.column(name).to_pylist()[-1]
            data = json.loads(value[0] if isinstance(value, list) else value)
            return Index(tuple(_summary(e) for e in data["episodes"]), int(data["max_tabs"]),
                         store.recording_id)
    raise ReplayError(f"{path}: no replay index in it; was it written by `vpa replay` "
                      "(or `vpa demo`)? Replay the episodes again to make one")
