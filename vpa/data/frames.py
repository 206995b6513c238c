"""One episode as arrays: the decoded frames, actions and states, keyed by step.

The cold read path of the dataset index. A well-formed episode is read by the fast path: the
MCAP chunks parsed straight from the file's bytes (:func:`vpa.log.chunks.read_chunks`), the
action and state messages cut out of their CDR with numpy, and the PNGs our writer makes
(8-bit, one "up" row filter) inflated with libdeflate and un-filtered with a running sum down the
rows, already in RGB order (:class:`_UpFilteredPng`). Anything else (a file the fast path
does not expect, a PNG with other filters) goes through
:class:`~vpa.log.reader.EpisodeReader` and OpenCV, which also name what is wrong with a bad
file. Both give the same arrays (tests/data/test_data_frames.py;
the speed-up is in docs/findings.md).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import cv2
import deflate  # libdeflate: inflates a small PNG 2-4x faster than zlib (docs/findings.md)
import numpy as np

from vpa.constants import (
    META_EPISODE,
    META_STATUS,
    PARTIAL_SUFFIX,
    STATUS_INCOMPLETE,
    TOPIC_ACTION,
    TOPIC_CONTEXT,
    TOPIC_IMAGE,
    TOPIC_STATE,
)
from vpa.errors import DatasetError, LogReadError
from vpa.log.checks import record_problems
from vpa.log.chunks import FastReadUnsupported, read_chunks
from vpa.log.metadata import EpisodeFacts
from vpa.log.reader import EpisodeReader, RawMessage
from vpa.log.schema import decode_image_msg


@dataclass(frozen=True)
class EpisodeArrays:
    """Everything the index keeps of one episode.

    Attributes:
        facts: the episode facts.
        status: ``complete`` or ``recovered``.
        steps: (N,) int64 steps of the frames, increasing.
        frames: (N, H, W, C) uint8.
        actions: (N, A) float64, NaN where a step has no action.
        states: (N, S) float64, NaN where a step has no state.
        context: (H, W, C) uint8 context image, or None.
    """

    facts: EpisodeFacts
    status: str
    steps: np.ndarray
    frames: np.ndarray
    actions: np.ndarray
    states: np.ndarray
    context: np.ndarray | None


def decode_into(msgs: list[RawMessage], out: np.ndarray, where: str) -> None:
    """Decode image messages into ``out`` (len(msgs), H, W, C) uint8 RGB, in place.

    Raises:
        DatasetError: an image does not decode or has another shape.
    """
    c = out.shape[3]
    flag = cv2.IMREAD_GRAYSCALE if c == 1 else cv2.IMREAD_COLOR
    offset = -1  # where the payload starts: the same in every message of one episode
    for i, m in enumerate(msgs):
        data = m.data
        if offset < 0 or int.from_bytes(data[offset - 4 : offset], "little") != (
                len(data) - offset):
            try:
                payload = decode_image_msg(data).data
            except LogReadError as exc:
                raise DatasetError(f"{where}: step {m.step}: {exc}") from exc
            offset = len(data) - len(payload)
        img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8, offset=offset), flag)
        if img is None or img.shape[:2] != out.shape[1:3]:
            got = "nothing decodable" if img is None else f"shape {img.shape}"
            raise DatasetError(f"{where}: image at step {m.step} is {got}, the episode "
                               f"declares {tuple(out.shape[1:])}")
        if c == 1:
            out[i, :, :, 0] = img
        else:  # OpenCV decodes BGR; cvtColor writes RGB in place (~1 µs; a numpy
            cv2.cvtColor(img, cv2.COLOR_BGR2RGB, dst=out[i])  # [..., ::-1] copy is ~15 µs)


def read_episode(path: str | Path) -> EpisodeArrays:
    """Read and decode one finished episode.

    Raises:
        DatasetError: unreadable, not a vpa episode, or inconsistent (two frames for one step,
            images that do not match the declared shape).
    """
    p = Path(path)
    if not p.name.endswith(PARTIAL_SUFFIX):
        try:
            return _read_fast(p)
        except (FastReadUnsupported, OSError):
            pass  # the full read below validates the file and names what is wrong
    return read_episode_scanned(p)


def read_episode_scanned(path: str | Path) -> EpisodeArrays:
    """:func:`read_episode` through the full scan (:class:`EpisodeReader`) and OpenCV.

    Raises:
        DatasetError: as :func:`read_episode`.
    """
    p = Path(path)
    try:
        ep = EpisodeReader(p)
        msgs = sorted(ep.messages(TOPIC_IMAGE), key=lambda m: m.step)
        action_steps, action_values = ep.actions()
        state_steps, state_values = ep.states()
        context_msgs = ep.messages(TOPIC_CONTEXT)
    except LogReadError as exc:
        raise DatasetError(str(exc)) from exc
    steps = np.fromiter((m.step for m in msgs), dtype=np.int64, count=len(msgs))
    if len(steps) > 1 and np.any(np.diff(steps) == 0):
        dup = int(steps[np.flatnonzero(np.diff(steps) == 0)[0]])
        raise DatasetError(f"{p}: step {dup} has two frames; the episode is malformed")
    h, w, c = ep.facts.image_shape
    frames = np.empty((len(msgs), h, w, c), dtype=np.uint8)
    decode_into(msgs, frames, str(p))
    context = None
    if context_msgs:
        ctx = np.empty((1, h, w, c), dtype=np.uint8)
        decode_into(context_msgs[:1], ctx, f"{p} {TOPIC_CONTEXT}")
        context = ctx[0]
    return EpisodeArrays(
        facts=ep.facts, status=ep.status, steps=steps, frames=frames,
        actions=_by_step(steps, action_steps, action_values, len(ep.facts.action_names)),
        states=_by_step(steps, state_steps, state_values, len(ep.facts.state_names)),
        context=context)


def _by_step(steps: np.ndarray, at: np.ndarray, values: np.ndarray, width: int) -> np.ndarray:
    """Values (M, K) at steps ``at`` → (N, K) rows aligned with ``steps`` (NaN elsewhere)."""
    width = values.shape[1] if values.ndim == 2 and values.shape[0] else width
    out = np.full((len(steps), width), np.nan)
    if len(at) and len(steps):
        pos = np.searchsorted(steps, at)
        ok = (pos < len(steps)) & (steps[np.minimum(pos, len(steps) - 1)] == at)
        out[pos[ok]] = values[ok]
    return out


# --- the fast path -------------------------------------------------------------------------------

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_CHUNK = struct.Struct(">I4s")
_PNG_COLOR_TYPE = {1: 0, 3: 2}  # channels -> PNG colour type (grey, RGB)
_FILTER_UP = 2


def _read_fast(p: Path) -> EpisodeArrays:
    """:func:`read_episode` for files as our writer makes them.

    Raises:
        FastReadUnsupported: anything else (the caller reads the file the full way).
    """
    found = read_chunks(p)
    records = found.metadata.get(META_EPISODE)
    if not records:
        raise FastReadUnsupported("no episode metadata")
    try:
        facts = EpisodeFacts.from_record(records[0], where=str(p))
    except LogReadError as exc:
        raise FastReadUnsupported(str(exc)) from exc
    status_records = found.metadata.get(META_STATUS)
    top = max((m[0] for msgs in found.messages.values() for m in msgs), default=-1)
    if record_problems(p, facts, top_step=top, messages=sum(map(len, found.messages.values())),
                       status_records=status_records or [], attachments=found.attachments):
        raise FastReadUnsupported("inconsistent episode")  # the full read names the problems
    status = status_records[-1].get("status", STATUS_INCOMPLETE) if status_records else (
        STATUS_INCOMPLETE)
    images = sorted(found.payloads(TOPIC_IMAGE), key=lambda m: m[0])
    steps = np.fromiter((m[0] for m in images), dtype=np.int64, count=len(images))
    if len(steps) > 1 and np.any(np.diff(steps) == 0):
        raise FastReadUnsupported("two frames for one step")
    h, w, c = facts.image_shape
    png = _UpFilteredPng(h, w, c)
    frames = png.decode([cdr for _, _, cdr in images])
    context = None
    ctx_msgs = found.payloads(TOPIC_CONTEXT)
    if ctx_msgs:
        context = png.decode([ctx_msgs[0][2]])[0]
    a_steps, a_values = _vectors_fast(found.payloads(TOPIC_ACTION), len(facts.action_names))
    s_steps, s_values = _vectors_fast(found.payloads(TOPIC_STATE), len(facts.state_names))
    return EpisodeArrays(
        facts=facts, status=status, steps=steps, frames=frames,
        actions=_by_step(steps, a_steps, a_values, len(facts.action_names)),
        states=_by_step(steps, s_steps, s_values, len(facts.state_names)), context=context)


class _UpFilteredPng:
    """Decodes the PNGs our writer makes (8-bit, not interlaced, every row "up"-filtered) of
    one image shape, from their CompressedImage CDR, into (N, H, W, C) uint8 RGB.

    Each PNG is inflated on its own (libdeflate); the "up" filter stores each row minus the row
    above, so the image is the running sum down the rows, mod 256, done for all N images at
    once, one row at a time (H vectorised adds over (N, W*C)). Anything else raises
    :class:`FastReadUnsupported` (OpenCV's PNG decoder reads it).
    """

    def __init__(self, h: int, w: int, c: int) -> None:
        self.shape = (h, w, c)
        self.ihdr = _PNG_CHUNK.pack(13, b"IHDR") + struct.pack(
            ">IIBBBBB", w, h, 8, _PNG_COLOR_TYPE.get(c, 0xFF), 0, 0, 0)
        self.row = 1 + w * c
        self.offset = -1  # where the PNG starts in the CDR: the same for one episode

    def decode(self, cdrs: list[memoryview]) -> np.ndarray:
        """(N, H, W, C) uint8 RGB images of N CompressedImage messages."""
        h, w, c = self.shape
        raw = np.frombuffer(b"".join([self._inflate(m) for m in cdrs]), dtype=np.uint8)
        rows = raw.reshape(len(cdrs), h, self.row)
        if np.any(rows[:, :, 0] != _FILTER_UP):
            raise FastReadUnsupported("PNG rows with other filters")
        out = np.empty((len(cdrs), h, w, c), dtype=np.uint8)
        flat = out.reshape(len(cdrs), h, w * c)
        flat[:, 0] = rows[:, 0, 1:]
        for r in range(1, h):  # uint8 adds wrap mod 256, as the filter does
            np.add(flat[:, r - 1], rows[:, r, 1:], out=flat[:, r])
        return out

    def _inflate(self, cdr: memoryview) -> bytes | bytearray:
        """The filtered rows of one PNG (H * (1 + W*C) bytes)."""
        off = self.offset
        if off < 0 or int.from_bytes(cdr[off - 4 : off], "little") != len(cdr) - off:
            try:
                payload = decode_image_msg(cdr).data
            except LogReadError as exc:
                raise FastReadUnsupported(str(exc)) from exc
            off = self.offset = len(cdr) - len(payload)
        png = cdr[off:]
        if png[:8] != _PNG_SIGNATURE or png[8:29] != self.ihdr:
            raise FastReadUnsupported("PNG of another size or kind")
        pos, idat = 33, []  # past the IHDR chunk and its CRC
        while True:
            if pos + 12 > len(png):
                raise FastReadUnsupported("PNG without IEND")
            n, kind = _PNG_CHUNK.unpack_from(png, pos)
            if kind == b"IDAT":
                idat.append(png[pos + 8 : pos + 8 + n])
            elif kind == b"IEND":
                break
            pos += 12 + n
        size = self.shape[0] * self.row
        try:
            data = idat[0] if len(idat) == 1 else b"".join(idat)
            raw = deflate.zlib_decompress(data, size)
        except (deflate.DeflateError, IndexError) as exc:
            raise FastReadUnsupported(f"PNG data: {exc}") from exc
        if len(raw) != size:
            raise FastReadUnsupported("PNG data of another size")
        return raw


def _vectors_fast(msgs: list[tuple[int, int, memoryview]], width: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Steps and values of ``vpa_msgs`` Action/State messages: little-endian CDR
    ``[header 4][uint32 step][uint32 n][float64 x n]``, all of one width."""
    steps = np.empty(len(msgs), dtype=np.int64)
    if not msgs:
        return steps, np.zeros((0, width), dtype=np.float64)
    size = 12 + 8 * width
    if any(len(m[2]) != size for m in msgs):
        raise FastReadUnsupported("vector messages of another width")
    blob = np.frombuffer(b"".join(m[2] for m in msgs), dtype=np.uint8).reshape(len(msgs), size)
    head = blob[:, :12].copy().view("<u4")  # (M, 3): CDR header, step, n
    if np.any(blob[:, :4] != np.array([0, 1, 0, 0], np.uint8)) or np.any(head[:, 2] != width):
        raise FastReadUnsupported("vector messages not little-endian CDR of their width")
    steps[:] = head[:, 1]
    values = blob[:, 12:].copy().view("<f8").astype(np.float64)
    if not np.all(np.isfinite(values)):
        raise FastReadUnsupported("non-finite vector values")
    return steps, values
