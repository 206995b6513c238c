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
from vpa.constants import STREAMS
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
        problems = []
        if self.stream not in STREAMS:
            problems.append(f"stream {self.stream!r} is not one of {STREAMS}")
        if not self.episode_id or "/" in self.episode_id or self.episode_id.startswith("."):
            problems.append(f"episode_id {self.episode_id!r} is not a plain file stem")
        if len(self.image_shape) != 3:
            problems.append(f"image_shape {self.image_shape!r} is not (H, W, C)")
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
        try:
            for key, text in record.items():
                if key not in known:
                    continue
                if key in _JSON_FIELDS:
                    value = json.loads(text)
                    if key in ("action_names", "state_names", "image_shape"):
                        value = tuple(value)
                    kwargs[key] = value
                elif key in ("seed", "created_ns"):
                    kwargs[key] = int(text)
                else:
                    kwargs[key] = text
            facts = cls(**kwargs)
        except (ValueError, TypeError, LogWriteError) as exc:
            raise LogReadError(f"{where}: vpa.episode metadata is malformed: {exc}") from exc
        return facts


def _json_value(value: Any) -> Any:
    """numpy scalars and arrays (common in env params) as plain JSON values."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")
