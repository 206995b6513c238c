"""Episode facts: what an episode is, stored in its MCAP metadata records.

``vpa.episode`` is written when recording starts (so a ``.partial`` is self-describing too);
``vpa.status`` is written by ``finish()`` or by recovery. MCAP metadata values are strings:
scalars are stored as text, structures as JSON.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from vpa import __version__
from vpa.constants import (
    IMAGE_CHANNELS,
    MAX_IMAGE_SIDE_PX,
    META_EPISODE,
    META_STATUS,
    STATUSES,
    STREAMS,
)
from vpa.errors import LogReadError, LogWriteError

_JSON_FIELDS = ("env_params", "action_names", "state_names", "image_shape", "extra")


def sha256_text(text: str) -> str:
    """Hex sha256 of UTF-8 text (used for recorder specs)."""
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class EpisodeFacts:
    """The facts of one episode, known when it starts.

    Attributes:
        episode_id: unique id; also the file stem.
        stream: ``labelled`` (observations + the actions causing them), ``observation``
            (observations only) or ``execution`` (a plan/act run).
        domain: the domain name, e.g. ``block-wall``; free text for real robots.
        source: what produced it: ``sim``, ``rosbag:<file>``, ``video:<file>``, ``act``...
        spec_name: name of the recorder spec (file stem) or conversion spec.
        spec_sha256: sha256 of the spec text (the attachment).
        seed: the episode's seed (-1 when not applicable).
        env_params: environment parameters of the episode (obstacle placements, sizes...).
        action_names: column names of ``/action`` data (empty when no actions).
        state_names: column names of ``/state`` data (empty when no state).
        image_shape: (H, W, C) of ``/observation/image``.
        vpa_version: the vpa version that wrote it.
        created_ns: wall-clock time the recording started, ns since the epoch.
        extra: anything else worth keeping (sync report of a conversion, task of an execution).
    """

    episode_id: str
    stream: str
    domain: str
    source: str
    spec_name: str = ""
    spec_sha256: str = ""
    seed: int = -1
    env_params: dict[str, Any] = field(default_factory=dict)
    action_names: tuple[str, ...] = ()
    state_names: tuple[str, ...] = ()
    image_shape: tuple[int, int, int] = (64, 64, 3)
    vpa_version: str = __version__
    created_ns: int = field(default_factory=time.time_ns)
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        problems = fact_problems(self)
        if problems:
            raise LogWriteError("; ".join(problems))

    def to_record(self) -> dict[str, str]:
        """The MCAP metadata record (str → str)."""
        out: dict[str, str] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _JSON_FIELDS:
                try:
                    out[f.name] = json.dumps(
                        value if not isinstance(value, tuple) else list(value),
                        sort_keys=True, default=_json_value)
                except (TypeError, ValueError) as exc:
                    raise LogWriteError(f"episode fact {f.name} = {value!r} is not JSON data: "
                                        f"{exc}; use str/int/float/bool/list/dict") from exc
            else:
                out[f.name] = str(value)
        return out

    @classmethod
    def from_record(cls, record: dict[str, str], where: str = "") -> EpisodeFacts:
        """Rebuild facts from a metadata record; unknown keys are kept in ``extra``.

        Raises:
            LogReadError: required keys are missing or values do not parse.
        """
        known = {f.name for f in fields(cls)}
        missing = [k for k in ("episode_id", "stream", "domain", "source") if k not in record]
        if missing:
            raise LogReadError(f"{where}: vpa.episode metadata lacks {missing}; not a vpa episode")
        kwargs: dict[str, Any] = {}
        problems = []
        for key, text in record.items():
            if key not in known:
                continue
            try:
                if key in _JSON_FIELDS:
                    value = json.loads(text)
                    if key in ("action_names", "state_names", "image_shape"):
                        if not isinstance(value, list):
                            raise ValueError(f"{value!r} is not a list")
                        value = tuple(value)
                    kwargs[key] = value
                elif key in ("seed", "created_ns"):
                    kwargs[key] = int(text)
                else:
                    kwargs[key] = text
            except ValueError as exc:
                problems.append(f"{key} = {text!r} does not parse ({exc})")
        if not problems:
            try:
                return cls(**kwargs)
            except LogWriteError as exc:  # __post_init__ lists every bad field
                problems.append(str(exc))
        raise LogReadError(f"{where}: {META_EPISODE} metadata is malformed: "
                           + "; ".join(problems))


def fact_problems(f: EpisodeFacts) -> list[str]:
    """Every problem of a set of facts, one phrase each naming the field (empty: valid)."""
    problems = []
    if f.stream not in STREAMS:
        problems.append(f"stream {f.stream!r} is not one of {STREAMS}")
    if not isinstance(f.episode_id, str) or not f.episode_id or "/" in f.episode_id or (
            f.episode_id.startswith(".")):
        problems.append(f"episode_id {f.episode_id!r} is not a plain file stem")
    shape = f.image_shape
    if not (isinstance(shape, tuple | list) and len(shape) == 3 and all(_is_int(v) for v in shape)
            and 1 <= shape[0] <= MAX_IMAGE_SIDE_PX and 1 <= shape[1] <= MAX_IMAGE_SIDE_PX
            and shape[2] in IMAGE_CHANNELS):
        shown = list(shape) if isinstance(shape, tuple | list) else shape
        problems.append(f"image_shape {shown!r} "
                        f"is not (H, W, C) with H, W integers in [1, {MAX_IMAGE_SIDE_PX}] and "
                        f"C one of {IMAGE_CHANNELS}")
    for name in ("env_params", "extra"):
        value = getattr(f, name)
        if not isinstance(value, dict):
            problems.append(f"{name} is {type(value).__name__} {value!r}, not an object "
                            "(a JSON dict)")
    for name in ("action_names", "state_names"):
        value = getattr(f, name)
        if not isinstance(value, tuple | list) or not all(isinstance(v, str) and v for v in value):
            problems.append(f"{name} {value!r} is not a list of non-empty strings")
        elif len(set(value)) != len(value):
            problems.append(f"{name} {list(value)!r} repeats a name")
    for name in ("domain", "source", "spec_name", "spec_sha256", "vpa_version"):
        if not isinstance(getattr(f, name), str):
            problems.append(f"{name} {getattr(f, name)!r} is not a string")
    for name in ("seed", "created_ns"):
        if not _is_int(getattr(f, name)):
            problems.append(f"{name} {getattr(f, name)!r} is not an integer")
    return problems


def _is_int(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


@dataclass(frozen=True)
class EpisodeStatus:
    """The last ``vpa.status`` record of a finished episode.

    Attributes:
        status: ``complete`` or ``recovered``.
        steps: highest step + 1 over every message.
        messages: message count (-1 when the record does not say).
    """

    status: str
    steps: int
    messages: int = -1

    @classmethod
    def from_record(cls, record: dict[str, str], where: str = "") -> EpisodeStatus:
        """Parse a ``vpa.status`` record.

        Raises:
            LogReadError: the status is missing or unknown, or the counts do not parse.
        """
        status = record.get("status")
        if status not in STATUSES:
            raise LogReadError(f"{where}: {META_STATUS} status {status!r} is not one of "
                               f"{STATUSES}; the file was not finished by vpa")
        counts = {}
        for key in ("steps", "messages"):
            text = record.get(key)
            if text is None and key == "messages":
                counts[key] = -1
                continue
            try:
                counts[key] = int(text)  # type: ignore[arg-type]
                if counts[key] < 0:
                    raise ValueError("negative")
            except (TypeError, ValueError):
                raise LogReadError(f"{where}: {META_STATUS} {key} = {text!r} is not a count"
                                   ) from None
        return cls(status, counts["steps"], counts["messages"])


def _json_value(value: Any) -> Any:
    """numpy scalars and arrays (common in env params) as plain JSON values."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")
