"""Actions drawn on the image: the world → pixel map and one arrow drawer per action kind.

World coordinates are metres on the table seen from above, x to the right, y up (away from
the camera's bottom edge); pixels are Rerun's image space, u to the right, v down, (0, 0) the
top-left corner. The part of the world the image shows comes from the episode's
``env_params``, first match wins:

- ``image_extent_m = [x_min, x_max, y_min, y_max]``: the rectangle the image shows exactly;
- ``table_size_m`` (or ``table_size``): a number (square) or ``[size_x, size_y]``; the table
  is centred on the origin and fills the image;
- neither: *normalised* coordinates, ``[-1, 1]`` on both axes spans the image; every replayed
  episode then says so (its info panel and a warning).

Drawers, tried in registry order (the first whose columns are present wins):

- ``grasp_drop`` (rope): ``grasp_x_m, grasp_y_m, drop_x_m, drop_y_m`` → an arrow from the
  grasp point to the drop point.
- ``displacement`` (blocks): ``dx_m, dy_m`` and, for two-block, ``block`` (the index of the
  block moved) → an arrow from the block's position at that step. The position comes from the
  state columns ``block{b}_x_m, block{b}_y_m`` (also ``block_{b}_x_m``; for block 0 also
  ``block_x_m``/``x_m``); without them the arrow starts at the image centre. Displacements
  are small (≤ 0.05 m on a 1.6 m table is 2 px at 64 px), so when the longest arrow of an
  episode is shorter than :data:`MIN_ARROW_PX` every arrow is drawn ``×k`` (integer) and the
  factor is written in the labels.

The action at step ``t`` is drawn on frame ``t``: it leads from that frame to the next.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

MIN_ARROW_PX = 8.0
EXTENT_KEYS = ("image_extent_m",)
TABLE_KEYS = ("table_size_m", "table_size")


@dataclass(frozen=True)
class PixelMap:
    """World rectangle shown by an image of ``width`` × ``height`` pixels.

    Attributes:
        x_min / x_max / y_min / y_max: world extent (left, right, bottom, top edge).
        width / height: image size in pixels.
        normalised: True when no extent was known and ``[-1, 1]²`` was assumed.
        source: where the extent came from (``env_params.<key>`` or ``normalised``).
    """

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    width: int
    height: int
    normalised: bool
    source: str

    def points(self, xy: np.ndarray) -> np.ndarray:
        """World points (N, 2) → pixel points (N, 2)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        u = (xy[:, 0] - self.x_min) / (self.x_max - self.x_min) * self.width
        v = (self.y_max - xy[:, 1]) / (self.y_max - self.y_min) * self.height
        return np.stack([u, v], axis=1)

    def vectors(self, dxy: np.ndarray) -> np.ndarray:
        """World displacements (N, 2) → pixel displacements (N, 2) (y flips)."""
        dxy = np.asarray(dxy, dtype=np.float64).reshape(-1, 2)
        du = dxy[:, 0] / (self.x_max - self.x_min) * self.width
        dv = -dxy[:, 1] / (self.y_max - self.y_min) * self.height
        return np.stack([du, dv], axis=1)

    @property
    def centre_px(self) -> np.ndarray:
        """The image centre in pixels (2,)."""
        return np.array([self.width / 2.0, self.height / 2.0])


def _finite_pair(value: Any) -> tuple[float, float] | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        return (float(value), float(value)) if math.isfinite(value) and value > 0 else None
    if isinstance(value, list | tuple) and len(value) == 2:
        pair = _finite_pair(value[0]), _finite_pair(value[1])
        if pair[0] is not None and pair[1] is not None:
            return pair[0][0], pair[1][0]
    return None


def pixel_map(env_params: dict[str, Any], image_shape: Sequence[int]) -> tuple[PixelMap, str]:
    """The world → pixel map of an episode.

    Args:
        env_params: the episode's environment parameters.
        image_shape: (H, W, C) of the observation images.

    Returns:
        The map, and a warning ('' when the extent was known).
    """
    h, w = int(image_shape[0]), int(image_shape[1])
    for key in EXTENT_KEYS:
        if key not in env_params:
            continue
        ext = env_params[key]
        if (isinstance(ext, list | tuple) and len(ext) == 4
                and all(isinstance(e, int | float) and math.isfinite(e) for e in ext)
                and ext[1] > ext[0] and ext[3] > ext[2]):
            return PixelMap(float(ext[0]), float(ext[1]), float(ext[2]), float(ext[3]), w, h,
                            False, f"env_params.{key}"), ""
        return _normalised(w, h), (f"env_params.{key} = {ext!r} is not [x_min, x_max, y_min, "
                                   "y_max]; actions drawn in normalised coordinates")
    for key in TABLE_KEYS:
        if key not in env_params:
            continue
        size = _finite_pair(env_params[key])
        if size is not None:
            sx, sy = size
            return PixelMap(-sx / 2, sx / 2, -sy / 2, sy / 2, w, h, False, f"env_params.{key}"), ""
        return _normalised(w, h), (f"env_params.{key} = {env_params[key]!r} is not a positive "
                                   "size; actions drawn in normalised coordinates")
    return _normalised(w, h), ("no image_extent_m or table_size_m in env_params; actions drawn "
                               "in normalised coordinates ([-1, 1] spans the image)")


def _normalised(w: int, h: int) -> PixelMap:
    return PixelMap(-1.0, 1.0, -1.0, 1.0, w, h, True, "normalised")


@dataclass(frozen=True)
class Arrows:
    """Arrows in pixel space, one per action row.

    Attributes:
        kind: the drawer that made them (``grasp_drop``, ``displacement``).
        origins / vectors: (N, 2) pixels, one row per action row.
        labels: one per arrow.
        note: how they are drawn, when not plainly (``displacements drawn ×4``).
        warning: what is wrong with them (block positions missing); '' if nothing.
    """

    kind: str
    origins: np.ndarray
    vectors: np.ndarray
    labels: list[str]
    note: str = ""
    warning: str = ""


@dataclass(frozen=True)
class ActionFrame:
    """What a drawer sees: the action and state columns of one episode."""

    action_names: tuple[str, ...]
    action_steps: np.ndarray  # (M,)
    actions: np.ndarray  # (M, A)
    state_names: tuple[str, ...]
    state_steps: np.ndarray  # (K,)
    states: np.ndarray  # (K, S)
    pmap: PixelMap

    def column(self, name: str) -> np.ndarray:
        """The action column called ``name`` (M,)."""
        return self.actions[:, self.action_names.index(name)]


ArrowDrawer = Callable[[ActionFrame], Arrows | None]


def _grasp_drop(f: ActionFrame) -> Arrows | None:
    need = ("grasp_x_m", "grasp_y_m", "drop_x_m", "drop_y_m")
    if not all(n in f.action_names for n in need):
        return None
    grasp = np.stack([f.column("grasp_x_m"), f.column("grasp_y_m")], axis=1)
    drop = np.stack([f.column("drop_x_m"), f.column("drop_y_m")], axis=1)
    origins = f.pmap.points(grasp)
    vectors = f.pmap.points(drop) - origins
    labels = [f"grasp ({g[0]:.3f}, {g[1]:.3f}) → drop ({d[0]:.3f}, {d[1]:.3f})"
              for g, d in zip(grasp, drop, strict=True)]
    return Arrows("grasp_drop", origins, vectors, labels)


def _block_xy(state_names: tuple[str, ...], block: int) -> tuple[int, int] | None:
    candidates = [(f"block{block}_x_m", f"block{block}_y_m"),
                  (f"block_{block}_x_m", f"block_{block}_y_m")]
    if block == 0:
        candidates += [("block_x_m", "block_y_m"), ("x_m", "y_m")]
    for cx, cy in candidates:
        if cx in state_names and cy in state_names:
            return state_names.index(cx), state_names.index(cy)
    return None


def _displacement(f: ActionFrame) -> Arrows | None:
    if not ("dx_m" in f.action_names and "dy_m" in f.action_names):
        return None
    dxy = np.stack([f.column("dx_m"), f.column("dy_m")], axis=1)
    blocks = (np.rint(f.column("block")).astype(np.int64) if "block" in f.action_names
              else np.zeros(len(dxy), dtype=np.int64))
    state_row = {int(s): i for i, s in enumerate(f.state_steps)}
    rows = np.fromiter((state_row.get(int(s), -1) for s in f.action_steps), dtype=np.int64,
                       count=len(dxy))
    xy = np.full((len(dxy), 2), np.nan)
    for b in np.unique(blocks):
        cols = _block_xy(f.state_names, int(b))
        pick = (blocks == b) & (rows >= 0)
        if cols is not None and pick.any():
            xy[pick] = f.states[rows[pick]][:, list(cols)]
    known = ~np.isnan(xy[:, 0])
    origins = np.tile(f.pmap.centre_px, (len(dxy), 1))
    origins[known] = f.pmap.points(xy[known])
    missing = int((~known).sum())
    vectors = f.pmap.vectors(dxy)
    note = warning = ""
    longest = float(np.max(np.linalg.norm(vectors, axis=1))) if len(vectors) else 0.0
    scale = 1
    if 0.0 < longest < MIN_ARROW_PX:
        scale = math.ceil(MIN_ARROW_PX / longest)
        vectors = vectors * scale
        note = f"displacements drawn ×{scale}"
    if missing:
        warning = (f"{missing} of {len(dxy)} action arrows start at the image centre (no block "
                   "position block{b}_x_m/_y_m in the state at that step)")
    two = "block" in f.action_names
    labels = [(f"block {b}: " if two else "") + f"dx {d[0]:+.3f} dy {d[1]:+.3f} m"
              + (f" (×{scale})" if scale > 1 else "")
              for b, d in zip(blocks, dxy, strict=True)]
    return Arrows("displacement", origins, vectors, labels, note, warning)


# The drawers by name, tried in this order.
ARROW_DRAWERS: dict[str, ArrowDrawer] = {"grasp_drop": _grasp_drop, "displacement": _displacement}


def make_arrows(frame: ActionFrame) -> Arrows | None:
    """Arrows for the actions of an episode, or None when no drawer knows its columns."""
    if len(frame.action_steps) == 0:
        return None
    for drawer in ARROW_DRAWERS.values():
        arrows = drawer(frame)
        if arrows is not None:
            return arrows
    return None
