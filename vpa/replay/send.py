"""Columnar sending: whole episodes go to Rerun as columns, never one ``rr.log`` per row.

Images travel as they are stored (PNG/JPEG bytes in ``EncodedImage`` blobs): nothing is
decoded on the way, the viewer decodes what it shows. Long columns are cut into chunks of
bounded rows and bytes so the viewer can page them.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import rerun as rr

from vpa.errors import ReplayError
from vpa.replay.layout import TIMELINE_LOG_TIME, TIMELINE_STEP

MAX_CHUNK_ROWS = 4096
MAX_CHUNK_BYTES = 4 << 20

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8\xff"


def media_type(blob: bytes) -> str:
    """``image/png`` or ``image/jpeg`` from the magic bytes ('' when neither)."""
    if blob.startswith(_PNG_MAGIC):
        return "image/png"
    if blob.startswith(_JPEG_MAGIC):
        return "image/jpeg"
    return ""


def _bounds(sizes: Sequence[int], max_rows: int, max_bytes: int) -> Iterable[tuple[int, int]]:
    start, total = 0, 0
    for i, size in enumerate(sizes):
        if i > start and (i - start >= max_rows or total + size > max_bytes):
            yield start, i
            start, total = i, 0
        total += size
    if start < len(sizes):
        yield start, len(sizes)


class ColumnSender:
    """Sends columns on the ``step`` and ``log_time`` timelines of one recording.

    Args:
        rec: the recording stream.
        max_rows / max_bytes: chunk bounds for image columns.

    Every send is strict: a malformed column raises :class:`ReplayError` naming the entity
    instead of Rerun's default of a warning and silently dropped data.
    """

    def __init__(self, rec: rr.RecordingStream, *, max_rows: int = MAX_CHUNK_ROWS,
                 max_bytes: int = MAX_CHUNK_BYTES) -> None:
        self.rec = rec
        self.max_rows = max_rows
        self.max_bytes = max_bytes
        self.rows_sent = 0

    def _send(self, entity: str, steps: np.ndarray, log_times_ns: np.ndarray,
              columns: Any) -> None:
        steps = np.asarray(steps, dtype=np.int64)
        times = np.asarray(log_times_ns, dtype=np.int64).astype("datetime64[ns]")
        if len(steps) == 0:
            return
        try:
            self.rec.send_columns(
                entity,
                indexes=[rr.TimeColumn(TIMELINE_STEP, sequence=steps),
                         rr.TimeColumn(TIMELINE_LOG_TIME, timestamp=times)],
                columns=columns, strict=True)
        except (ValueError, TypeError, RuntimeError) as exc:
            raise ReplayError(f"{entity}: Rerun refused the column ({exc})") from exc
        self.rows_sent += len(steps)

    def images(self, entity: str, steps: np.ndarray, log_times_ns: np.ndarray,
               blobs: Sequence[bytes]) -> None:
        """Encoded images (PNG/JPEG bytes), one per step, in bounded chunks."""
        types = [media_type(b) or "image/png" for b in blobs]
        for lo, hi in _bounds([len(b) for b in blobs], self.max_rows, self.max_bytes):
            self._send(entity, steps[lo:hi], log_times_ns[lo:hi],
                       rr.EncodedImage.columns(blob=list(blobs[lo:hi]), media_type=types[lo:hi]))

    def scalars(self, entity: str, steps: np.ndarray, log_times_ns: np.ndarray,
                values: np.ndarray) -> None:
        """One scalar series."""
        self._send(entity, steps, log_times_ns,
                   rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)))

    def arrows(self, entity: str, steps: np.ndarray, log_times_ns: np.ndarray,
               origins: np.ndarray, vectors: np.ndarray, labels: Sequence[str]) -> None:
        """One 2-D arrow per step."""
        self._send(entity, steps, log_times_ns,
                   rr.Arrows2D.columns(origins=origins, vectors=vectors, labels=list(labels)))

    def text_log(self, entity: str, steps: np.ndarray, log_times_ns: np.ndarray,
                 texts: Sequence[str], levels: Sequence[str]) -> None:
        """One log line per step."""
        self._send(entity, steps, log_times_ns,
                   rr.TextLog.columns(text=list(texts), level=list(levels)))

    def documents(self, entity: str, steps: np.ndarray, log_times_ns: np.ndarray,
                  texts: Sequence[str]) -> None:
        """One markdown document per step (each replaces the one before in the view)."""
        self._send(entity, steps, log_times_ns,
                   rr.TextDocument.columns(text=list(texts),
                                           media_type=[rr.MediaType.MARKDOWN] * len(texts)))

    def boxes(self, entity: str, steps: np.ndarray, log_times_ns: np.ndarray,
              centers: np.ndarray, half_sizes: np.ndarray, labels: Sequence[str]) -> None:
        """One 2-D box per step, in image pixels."""
        self._send(entity, steps, log_times_ns,
                   rr.Boxes2D.columns(centers=centers, half_sizes=half_sizes,
                                      labels=list(labels)))

    def static(self, entity: str, archetype: Any) -> None:
        """Static data (shown on every timeline)."""
        try:
            self.rec.log(entity, archetype, static=True, strict=True)
        except (ValueError, TypeError, RuntimeError) as exc:
            raise ReplayError(f"{entity}: Rerun refused the static data ({exc})") from exc
