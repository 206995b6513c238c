"""One episode as arrays: the decoded frames, actions and states, keyed by step.

The cold read path of the dataset index. It reads through :class:`~vpa.log.reader.EpisodeReader`
and decodes the PNG payloads itself, straight into one array per episode (OpenCV decodes BGR;
``cvtColor`` writes RGB into the output, much faster than a negative-stride numpy copy).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from vpa.constants import TOPIC_CONTEXT, TOPIC_IMAGE
from vpa.errors import DatasetError, LogReadError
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
