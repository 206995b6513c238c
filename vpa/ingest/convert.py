"""What rosbag and video conversion share: the episode buffer, content ids, publishing.

An episode is buffered whole (frames already preprocessed and PNG-encoded, spilled to a
temporary file beyond 256 MiB) and written through :class:`~vpa.log.writer.EpisodeWriter` only
when it is complete, so bad input met halfway never leaves a half-written episode behind; a
process killed while writing leaves a ``.partial`` (never a valid-looking file), which a rerun
replaces.

Episode ids come from content: ``<kind>-`` + sha256 of the spec's sha256, the episode's index
in its source and a digest of what the episode holds (frame times and pixels, action and state
steps, times and values, the context image). Converting the same source with the same spec
gives the same ids; a rerun finds each episode and skips it — never a duplicate, never an
overwrite.
"""

from __future__ import annotations

import hashlib
import struct
import tempfile
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vpa.constants import EPISODE_SUFFIX, PARTIAL_SUFFIX, TOPIC_CONTEXT
from vpa.errors import ConvertError
from vpa.log.metadata import EpisodeFacts
from vpa.log.writer import EpisodeWriter

# PNG with one fixed row filter ("up") instead of libpng's adaptive choice: 2-4x faster to
# encode and faster to decode, files a few percent larger. Still plain lossless PNG.
_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1]
if hasattr(cv2, "IMWRITE_PNG_FILTER"):
    _PNG_PARAMS += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]

ID_VERSION = b"vpa-convert-1"
ID_HEX = 20  # 80 bits of the hash
SPILL_BYTES = 256 << 20
FLUSH_EVERY = 64  # steps between chunk flushes when writing a converted episode


class EpisodeBuffer:
    """One episode being assembled: frames, per-step actions and states, a context image."""

    def __init__(self) -> None:
        self.times_ns: list[int] = []
        self.shape: tuple[int, int, int] | None = None
        self.actions: dict[int, tuple[int, np.ndarray]] = {}
        self.states: dict[int, tuple[int, np.ndarray]] = {}
        self.context: tuple[int, np.ndarray] | None = None
        self._store = tempfile.SpooledTemporaryFile(max_size=SPILL_BYTES)  # noqa: SIM115
        self._spans: list[tuple[int, int]] = []
        self._pixels = hashlib.sha256()

    def __len__(self) -> int:
        return len(self.times_ns)

    def add_frame(self, time_ns: int, image: np.ndarray, png: bytes | None = None) -> int:
        """Append a preprocessed frame; returns its step.

        Args:
            time_ns: its log time.
            image: the preprocessed frame.
            png: its :func:`encode_png_fast` bytes, when a worker thread made them already.

        Raises:
            ConvertError: its shape differs from the episode's first frame.
        """
        shape = (int(image.shape[0]), int(image.shape[1]), int(image.shape[2]))
        if self.shape is None:
            self.shape = shape
        elif shape != self.shape:
            raise ConvertError(f"preprocessed frame {len(self)} is {shape}, earlier frames are "
                               f"{self.shape}")
        if png is None:
            png = encode_png_fast(image)
        pos = self._store.tell()
        self._store.write(png)
        self._spans.append((pos, len(png)))
        self._pixels.update(struct.pack("<q", time_ns))
        self._pixels.update(np.ascontiguousarray(image).data)
        self.times_ns.append(time_ns)
        return len(self.times_ns) - 1

    def frames(self) -> Iterator[tuple[int, int, bytes]]:
        """(step, log time, PNG bytes) of every frame."""
        for step, (pos, n) in enumerate(self._spans):
            self._store.seek(pos)
            yield step, self.times_ns[step], self._store.read(n)
        self._store.seek(0, 2)

    def digest(self) -> bytes:
        """sha256 over everything the episode holds."""
        h = hashlib.sha256(self._pixels.digest())
        for tag, table in ((b"A", self.actions), (b"S", self.states)):
            for step in sorted(table):
                t, values = table[step]
                h.update(tag + struct.pack("<qq", step, t) + values.astype("<f8").tobytes())
        if self.context is not None:
            h.update(b"C" + struct.pack("<q", self.context[0]) + self.context[1].tobytes())
        return h.digest()

    def close(self) -> None:
        """Drop the buffered frames."""
        self._store.close()


def encode_png_fast(image: np.ndarray) -> bytes:
    """PNG bytes of a uint8 (H, W, 1) or (H, W, 3) RGB image (fixed "up" row filter).

    Raises:
        ConvertError: the image does not encode.
    """
    bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.shape[2] == 3 else image
    ok, buf = cv2.imencode(".png", bgr, _PNG_PARAMS)
    if not ok:
        raise ConvertError(f"PNG encoding failed for an image of shape {image.shape}")
    return buf.tobytes()


def episode_id(kind: str, spec_sha256: str, index: int, digest: bytes) -> str:
    """The content id of an episode: ``<kind>-<hex>``."""
    h = hashlib.sha256(ID_VERSION + b"\0" + spec_sha256.encode() + b"\0"
                       + struct.pack("<q", index) + digest)
    return f"{kind}-{h.hexdigest()[:ID_HEX]}"


@dataclass
class EpisodeResult:
    """What happened to one episode of a conversion."""

    episode_id: str
    frames: int
    status: str  # written | exists
    sync: dict[str, Any] = field(default_factory=dict)


@dataclass
class ConvertReport:
    """The result of a conversion (printed by ``vpa convert``, as JSON with ``--json``).

    Attributes:
        out: the dataset folder.
        sources: the bags or videos converted.
        episodes: one entry per episode found (written or already there).
        too_short: episodes skipped for having fewer than ``min_frames`` frames.
        too_short_frames: the frame count of each of them.
        min_frames: the spec's ``[episodes] min_frames``.
        frames: frames kept in all.
        messages: messages (or video frames) read in all.
        interrupted: a camera capture was stopped by Ctrl-C (what was complete was kept).
    """

    out: str
    sources: list[str] = field(default_factory=list)
    episodes: list[EpisodeResult] = field(default_factory=list)
    too_short: int = 0
    too_short_frames: list[int] = field(default_factory=list)
    min_frames: int = 1
    frames: int = 0
    messages: int = 0
    interrupted: bool = False

    @property
    def written(self) -> int:
        """Episodes written by this run."""
        return sum(e.status == "written" for e in self.episodes)

    @property
    def existing(self) -> int:
        """Episodes found already converted (skipped)."""
        return sum(e.status == "exists" for e in self.episodes)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        d = asdict(self)
        d["written"] = self.written
        d["existing"] = self.existing
        return d


def publish(out: Path, facts: EpisodeFacts, buf: EpisodeBuffer, spec_text: str) -> str:
    """Write a complete buffered episode unless it is there already.

    Returns:
        ``written`` or ``exists``.
    """
    final = out / f"{facts.episode_id}{EPISODE_SUFFIX}"
    if final.exists():
        return "exists"
    partial = out / f"{facts.episode_id}{PARTIAL_SUFFIX}"
    if partial.exists():
        # Same id, same content: an interrupted run of this very conversion. Not data.
        partial.unlink()
    with EpisodeWriter(out, facts, spec_text=spec_text, flush_every=FLUSH_EVERY) as ep:
        if buf.context is not None:
            ep.image(0, buf.context[1], topic=TOPIC_CONTEXT, log_time_ns=buf.context[0])
        for step, t, png in buf.frames():
            ep.encoded_image(step, png, log_time_ns=t)
            if step in buf.states:
                ep.state(step, buf.states[step][1], log_time_ns=buf.states[step][0])
            if step in buf.actions:
                ep.action(step, buf.actions[step][1], log_time_ns=buf.actions[step][0])
    return "written"


def prepare_out(out: str | Path) -> Path:
    """The output folder, created if missing.

    Raises:
        ConvertError: it exists and is not a folder, or cannot be created.
    """
    p = Path(out)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as exc:
        raise ConvertError(f"{p}: --out must be a folder") from exc
    except OSError as exc:
        raise ConvertError(f"{p}: cannot create the output folder ({exc.strerror})") from exc
    return p
