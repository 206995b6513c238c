"""The conversion spec: which topics are what, how episodes are cut, how images are processed.

A TOML file, read into one frozen dataclass; unknown keys are errors. Every section and key:

    name = "rope-pr2"                  # spec name (default: the file stem)
    domain = "rope"                    # the episodes' domain

    [topics]                           # rosbag only
    image = "/kinect/rgb/image_raw"    # sensor_msgs/Image (any common encoding), CompressedImage,
                                       # foxglove.RawImage / CompressedImage
    action = "/poke"                   # optional; with it the stream is `labelled`
    action_fields = ["linear.x"]       # optional: field paths to keep (default: every number)
    action_mode = "auto"               # "value", "delta" (change between frames), "auto": delta
                                       # for Pose/PoseStamped, value for the rest
    state = ""                         # optional numeric state topic (→ /state)
    state_fields = []
    context = ""                       # optional obstacle-only image topic (→ /observation/context)

    [sync]
    max_age_s = 0.5                    # an action older than this (vs. its frame) is no match
    lookup = "next_frame"              # u_t = latest action at or before frame t+1 ("next_frame")
                                       # or at or before frame t ("this_frame"; a held command)

    [images]
    depth_max_m = 4.0                  # depth images: this depth (m) and beyond is 255

    [episodes]
    reset_topic = ""                   # rosbag: any message here starts a new episode
    gap_s = 0.0                        # a gap between frames longer than this starts one (0: off)
    max_frames = 0                     # at most this many frames per episode (0: no limit)
    min_frames = 2                     # shorter episodes are skipped
    stride = 1                         # keep every stride-th frame

    [video]                            # video only
    fps = 0.0                          # frame rate when the source has no timestamps (0: from it)
    max_frames = 0                     # stop after this many frames in all (0: to the end)

    [preprocess]                       # see vpa.ingest.preprocess
    size = 64
    steps = [{op = "crop", x = 80, y = 0, width = 480, height = 480}, {op = "grayscale"}]

The resolved spec is attached to every episode as canonical TOML (:meth:`ConvertSpec.to_toml`);
its :attr:`ConvertSpec.sha256` (text plus the content of files it reads) goes into episode ids.
Keys added after the first release (:data:`LATER_KEYS`) are written only when they differ from
their default, so a spec that does not use them keeps its text, and its episodes their ids.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vpa.constants import STREAM_LABELLED, STREAM_OBSERVATION
from vpa.errors import SpecError
from vpa.ingest.preprocess import Preprocess

LOOKUPS = ("next_frame", "this_frame")
ACTION_MODES = ("auto", "value", "delta")
LATER_KEYS = {"topics": ("action_mode",), "images": ("depth_max_m",)}
"""Keys that :meth:`ConvertSpec.to_toml` writes only when they are not at their default."""


@dataclass(frozen=True)
class TopicsSpec:
    """Bag topics and what they are.

    Attributes:
        image: the camera topic (``sensor_msgs/Image`` or ``CompressedImage``); required for a
            rosbag.
        action: the action topic (``Float32/64MultiArray`` or any message with numbers); empty
            for observation-only episodes.
        action_fields: field paths of the action message to keep, in order (empty: every
            numeric field except ``header``/``layout``); a path keeps everything under it
            (``position`` of a ``JointState``, ``twist.linear`` of a ``TwistStamped``).
        action_mode: ``value``: the action is the message's numbers; ``delta``: the change
            of the numbers from frame t to frame t+1 (a pose stream; orientation quaternions
            change by the relative rotation); ``auto``: ``delta`` for ``Pose``/``PoseStamped``,
            ``value`` otherwise.
        state: a numeric state topic (ground truth, joint states...); empty for none.
        state_fields: field paths of the state message to keep (empty: every number).
        context: an obstacle-only image topic; its latest message at or before an episode's
            first frame becomes that episode's context image.
    """

    image: str = ""
    action: str = ""
    action_fields: tuple[str, ...] = ()
    action_mode: str = "auto"
    state: str = ""
    state_fields: tuple[str, ...] = ()
    context: str = ""


@dataclass(frozen=True)
class SyncSpec:
    """How actions (and states) are matched to frames, by bag time, never from the future.

    Attributes:
        max_age_s: the largest age of a matching message, in seconds.
        lookup: ``next_frame``: the action at step t is the latest action at or before frame
            t+1 (the frame it led to); ``this_frame``: the latest at or before frame t (a held
            command). States always use the latest at or before their own frame.
    """

    max_age_s: float = 0.5
    lookup: str = "next_frame"


@dataclass(frozen=True)
class ImagesSpec:
    """How image messages become pixels.

    Attributes:
        depth_max_m: depth images (``16UC1`` mm, ``32FC1`` m, ``compressedDepth``) become one
            channel, 0 at the camera and 255 at this depth (and beyond); unknown depth is 0.
    """

    depth_max_m: float = 4.0


@dataclass(frozen=True)
class EpisodesSpec:
    """Where episodes start and end.

    Attributes:
        reset_topic: any message on this topic starts a new episode (rosbag).
        gap_s: a gap longer than this between kept frames starts a new episode (0: off).
        max_frames: an episode is cut after this many frames (0: no limit).
        min_frames: episodes with fewer frames are skipped (and reported).
        stride: keep every ``stride``-th image message.
    """

    reset_topic: str = ""
    gap_s: float = 0.0
    max_frames: int = 0
    min_frames: int = 2
    stride: int = 1


@dataclass(frozen=True)
class VideoSpec:
    """Video sources.

    Attributes:
        fps: the frame rate to assume when the source gives no timestamps (0: use the
            source's; a camera uses the clock).
        max_frames: stop after this many frames in all (0: to the end of the file; a camera
            then runs until Ctrl-C).
    """

    fps: float = 0.0
    max_frames: int = 0


_SECTIONS: dict[str, type] = {"topics": TopicsSpec, "sync": SyncSpec, "images": ImagesSpec,
                              "episodes": EpisodesSpec, "video": VideoSpec}
_TOP_KEYS = ("name", "domain", "topics", "sync", "images", "episodes", "video", "preprocess")


@dataclass(frozen=True)
class ConvertSpec:
    """A resolved conversion spec (see the module docstring for the TOML).

    Attributes:
        name: the spec's name (recorded as the episodes' ``spec_name``).
        domain: the episodes' domain.
        topics / sync / images / episodes / video: the sections.
        preprocess: the image pipeline.
        path: the file it was read from (None when built in code).
    """

    name: str = "convert"
    domain: str = "real"
    topics: TopicsSpec = field(default_factory=TopicsSpec)
    sync: SyncSpec = field(default_factory=SyncSpec)
    images: ImagesSpec = field(default_factory=ImagesSpec)
    episodes: EpisodesSpec = field(default_factory=EpisodesSpec)
    video: VideoSpec = field(default_factory=VideoSpec)
    preprocess: Preprocess = field(default_factory=Preprocess)
    path: Path | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        where = str(self.path) if self.path else "spec"
        problems = []
        if self.sync.max_age_s <= 0:
            problems.append(f"[sync] max_age_s = {self.sync.max_age_s} must be > 0")
        if self.sync.lookup not in LOOKUPS:
            problems.append(f"[sync] lookup = {self.sync.lookup!r}; allowed: "
                            f"{', '.join(LOOKUPS)}")
        if self.topics.action_mode not in ACTION_MODES:
            problems.append(f"[topics] action_mode = {self.topics.action_mode!r}; allowed: "
                            f"{', '.join(ACTION_MODES)}")
        if not self.images.depth_max_m > 0:
            problems.append(f"[images] depth_max_m = {self.images.depth_max_m} must be > 0")
        e = self.episodes
        if e.gap_s < 0 or e.max_frames < 0 or e.min_frames < 1 or e.stride < 1:
            problems.append("[episodes] needs gap_s >= 0, max_frames >= 0, min_frames >= 1, "
                            f"stride >= 1; got {dataclasses.asdict(e)}")
        if self.video.fps < 0 or self.video.max_frames < 0:
            problems.append("[video] needs fps >= 0 and max_frames >= 0")
        if not self.name or not self.domain:
            problems.append("name and domain must not be empty")
        if problems:
            raise SpecError(f"{where}: " + "; ".join(problems))

    @property
    def stream(self) -> str:
        """``labelled`` when an action topic is mapped, else ``observation``."""
        return STREAM_LABELLED if self.topics.action else STREAM_OBSERVATION

    # --- reading -----------------------------------------------------------------------------
    @classmethod
    def from_file(cls, path: str | Path) -> ConvertSpec:
        """Read a spec file.

        Raises:
            SpecError: unreadable, not TOML, an unknown key, a bad value.
        """
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as exc:
            raise SpecError(f"{p}: cannot read the spec ({exc.strerror or exc})") from exc
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise SpecError(f"{p}: not valid TOML: {exc}") from exc
        return cls.from_dict(data, where=str(p), base_dir=p.parent, default_name=p.stem,
                             path=p)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, where: str = "spec",
                  base_dir: Path | None = None, default_name: str = "convert",
                  path: Path | None = None) -> ConvertSpec:
        """Build a spec from a parsed TOML table.

        Raises:
            SpecError: an unknown key (naming it and the allowed keys) or a bad value.
        """
        unknown = sorted(set(data) - set(_TOP_KEYS))
        if unknown:
            raise SpecError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: "
                            f"{', '.join(_TOP_KEYS)}")
        kwargs: dict[str, Any] = {
            "name": _typed(data.get("name", default_name), str, f"{where}: name"),
            "domain": _typed(data.get("domain", "real"), str, f"{where}: domain"),
        }
        for key, section_cls in _SECTIONS.items():
            kwargs[key] = _section(section_cls, data.get(key, {}), f"{where} [{key}]")
        kwargs["preprocess"] = Preprocess.from_dict(data.get("preprocess"),
                                                    where=f"{where} [preprocess]",
                                                    base_dir=base_dir)
        return cls(path=path, **kwargs)

    # --- writing -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The resolved spec as a plain table (what :meth:`to_toml` writes)."""
        out: dict[str, Any] = {"name": self.name, "domain": self.domain}
        for key in _SECTIONS:
            out[key] = {k: list(v) if isinstance(v, tuple) else v
                        for k, v in dataclasses.asdict(getattr(self, key)).items()}
        out["preprocess"] = self.preprocess.to_dict()
        return out

    def to_toml(self) -> str:
        """The resolved spec as canonical TOML (attached to every episode it made)."""
        d = self.to_dict()
        lines = [f"name = {_toml(d['name'])}", f"domain = {_toml(d['domain'])}"]
        for key in (*_SECTIONS, "preprocess"):
            later = LATER_KEYS.get(key, ())
            defaults = dataclasses.asdict(_SECTIONS[key]()) if key in _SECTIONS else {}
            items = [(k, v) for k, v in d[key].items()
                     if k not in later or v != defaults[k]]
            if items or not later:
                lines += ["", f"[{key}]"]
                lines += [f"{k} = {_toml(v)}" for k, v in items]
        for p in self.preprocess.files():
            digest = hashlib.sha256(p.read_bytes()).hexdigest() if p.exists() else "missing"
            lines.append(f"# file {p.name} sha256 {digest}")
        return "\n".join(lines) + "\n"

    @property
    def sha256(self) -> str:
        """sha256 of the canonical TOML (which records the hashes of files it reads)."""
        return hashlib.sha256(self.to_toml().encode()).hexdigest()


def _toml(value: Any) -> str:
    """A TOML value (inline form) for the types a spec holds."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    raise SpecError(f"cannot write {value!r} as TOML")


def _typed(value: Any, kind: type, where: str) -> Any:
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if (isinstance(value, bool) and kind is not bool) or not isinstance(value, kind):
        raise SpecError(f"{where} = {value!r} must be {kind.__name__}")
    return value


def _section(cls: type, table: Any, where: str) -> Any:
    """Build the dataclass ``cls`` from a TOML table, checking keys and types."""
    names = [f.name for f in dataclasses.fields(cls)]
    if not isinstance(table, Mapping):
        raise SpecError(f"{where}: must be a table with keys {', '.join(names)}")
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise SpecError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: "
                        f"{', '.join(names)}")
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        hint = hints[key]
        if typing.get_origin(hint) is tuple:
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise SpecError(f"{where}: {key} = {value!r} must be a list of strings")
            kwargs[key] = tuple(value)
        else:
            kind = hint if isinstance(hint, type) else _first_type(hint)
            kwargs[key] = _typed(value, kind, f"{where}: {key}")
    return cls(**kwargs)


def _first_type(hint: Any) -> type:
    if isinstance(hint, types.UnionType):
        return typing.get_args(hint)[0]  # pragma: no cover - no unions in sections today
    raise SpecError(f"unsupported spec field type {hint!r}")  # pragma: no cover
