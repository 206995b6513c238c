"""Dataset folders: a folder of episode files, nothing else required.

``DIR/<id>.mcap`` are episodes; ``DIR/<id>.mcap.partial`` are unfinished recordings (never
data); ``DIR/index/`` is a rebuildable projection (see ``vpa build``). Any other file is
ignored.
"""

from __future__ import annotations

import os
from pathlib import Path

from vpa.constants import EPISODE_SUFFIX, PARTIAL_SUFFIX
from vpa.errors import DatasetError


def _folder(folder: str | Path) -> Path:
    p = Path(folder)
    if not p.is_dir():
        what = "not a folder" if p.exists() else "no such directory"
        raise DatasetError(f"{p}: not a dataset folder ({what})")
    return p


def list_episodes(folder: str | Path) -> list[Path]:
    """Finished episode files of a dataset folder, sorted by name."""
    return sorted(q for q in _folder(folder).iterdir()
                  if q.name.endswith(EPISODE_SUFFIX) and q.is_file())


def list_partials(folder: str | Path) -> list[Path]:
    """Unfinished (``.partial``) recordings of a dataset folder, sorted by name."""
    return sorted(q for q in _folder(folder).iterdir()
                  if q.name.endswith(PARTIAL_SUFFIX) and q.is_file())


def move_aside(path: Path, aside: Path) -> Path:
    """Move a file (a killed run's ``.partial``) into folder ``aside``, never overwriting.

    Returns:
        Its new path (``NAME``, or ``NAME.1``, ``NAME.2``, ... when taken).
    """
    aside.mkdir(parents=True, exist_ok=True)
    target, n = aside / path.name, 1
    while target.exists():
        target, n = aside / f"{path.name}.{n}", n + 1
    os.replace(path, target)
    return target
