"""Kinematic block worlds: axis-aligned square blocks sliding on a table among walls.

Shared by :mod:`vpa.sim.two_block` and :mod:`vpa.sim.block_wall`. Blocks move kinematically:
a displacement is resolved analytically, one axis at a time (x, then y), against the table
edges, the walls and the other blocks, stopping at contact. A push that is blocked on one
axis therefore still moves along the other, so a block pushed diagonally into a wall slides
along it. No physics is stepped: rigid blocks pushed quasi-statically need none, and the
recorder's budget (≥ 350 transitions/s with rendering) rules it out.

pybullet still holds the scene (table, walls and blocks as visual bodies in the domain's own
``DIRECT`` client) so that ``renderer="pybullet"`` renders it with the tiny renderer; the
default ``"numpy"`` renderer draws the same scene from the state (see :mod:`vpa.sim.render`
for the measurements behind that choice).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from vpa.errors import SimError
from vpa.sim._bullet import p
from vpa.sim.base import Env, FloatArray, ImageArray, connect_direct
from vpa.sim.render import (
    IMAGE_SIZE_PX,
    Rgb,
    TopDownCamera,
    blank,
    fill_box,
    pybullet_rgba,
    render_pybullet,
)

TABLE_RGB: Rgb = (200, 200, 200)
"""Table colour of the block domains."""

_BLOCK_HEIGHT_M = 0.05
_WALL_HEIGHT_M = 0.1
_HIDDEN_Z_M = -50.0  # far below the camera's depth range: hidden from pybullet renders
_TOUCH_TOL_M = 1e-9  # states exactly at contact (as slide produces them) are valid


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle on the table.

    Attributes:
        center_xy: Centre ``(x, y)``, metres.
        half_xy: Half side lengths ``(hx, hy)``, metres.
    """

    center_xy: tuple[float, float]
    half_xy: tuple[float, float]

    def expanded(self, margin_xy: tuple[float, float]) -> tuple[FloatArray, FloatArray]:
        """``(lo, hi)`` corners of this rectangle grown by ``margin_xy`` on every side."""
        c = np.asarray(self.center_xy, dtype=np.float64)
        h = np.asarray(self.half_xy, dtype=np.float64) + np.asarray(margin_xy, dtype=np.float64)
        return c - h, c + h


def slide(
    center_xy: FloatArray,
    delta_xy: FloatArray,
    limit_xy: float,
    obstacles: Sequence[tuple[FloatArray, FloatArray]],
) -> tuple[FloatArray, bool]:
    """Move a point by ``delta_xy``, x then y, stopping at the limits and obstacle boxes.

    The moving box is represented by its centre; ``obstacles`` are already grown by its half
    size (Minkowski sum), so contact is the centre touching a grown box. The sweep is exact
    whatever the step length: an obstacle between start and end stops the motion at its face.

    Args:
        center_xy: Start centre, ``(2,)``.
        delta_xy: Requested displacement, ``(2,)``.
        limit_xy: The centre stays within ``[-limit_xy, limit_xy]`` on both axes.
        obstacles: ``(lo, hi)`` corners of grown obstacle boxes.

    Returns:
        The end centre and whether any part of the displacement was stopped.
    """
    pos = np.array(center_xy, dtype=np.float64)
    blocked = False
    for axis in (0, 1):
        other = 1 - axis
        start = float(pos[axis])
        wanted = start + float(delta_xy[axis])
        end = min(max(wanted, -limit_xy), limit_xy)
        for lo, hi in obstacles:
            # Touching (within _TOUCH_TOL_M) on the other axis is not overlapping: slide past.
            if not lo[other] + _TOUCH_TOL_M < pos[other] < hi[other] - _TOUCH_TOL_M:
                continue
            # A start a rounding error inside a face counts as on it: stop there, never enter.
            if end > start and start <= lo[axis] + _TOUCH_TOL_M and end > lo[axis]:
                end = max(min(end, float(lo[axis])), start)
            elif end < start and start >= hi[axis] - _TOUCH_TOL_M and end < hi[axis]:
                end = min(max(end, float(hi[axis])), start)
        blocked = blocked or bool(end != wanted)
        pos[axis] = end
    return pos, blocked


class BlocksEnv(Env):
    """Base of the kinematic block domains: state = block centres ``(x0, y0, x1, y1, ...)``.

    Subclasses set the class attributes of :class:`Env`, call :meth:`_set_walls` when the
    walls change, and implement the action mapping.
    """

    def __init__(
        self,
        *,
        table_size_m: float,
        block_size_m: float,
        block_colors: Sequence[Rgb],
        wall_color: Rgb,
        wall_count: int,
        renderer: str,
        success_threshold_m: float,
    ) -> None:
        super().__init__(success_threshold_m)
        self._table_half_m = table_size_m / 2.0
        self._block_half_m = block_size_m / 2.0
        self._limit_m = self._table_half_m - self._block_half_m
        self._block_colors = tuple(block_colors)
        self._wall_color = wall_color
        self._renderer = renderer
        self._camera = TopDownCamera(self._table_half_m, IMAGE_SIZE_PX)
        self._pos = np.zeros((len(block_colors), 2), dtype=np.float64)
        self._walls: list[Rect] = []
        self._context_image: ImageArray | None = None
        self._client = connect_direct(self.name)
        self._build_scene(wall_count)

    # ----------------------------------------------------------------- scene

    def _build_scene(self, wall_count: int) -> None:
        cid = self._client
        # The table is drawn a little larger than the view so no image edge samples its rim.
        table_half = self._table_half_m * 1.1
        table = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=[table_half, table_half, 0.01],
            rgbaColor=pybullet_rgba(TABLE_RGB),
            physicsClientId=cid,
        )
        p.createMultiBody(0, -1, table, [0.0, 0.0, -0.01], physicsClientId=cid)
        self._block_bodies = []
        for color in self._block_colors:
            shape = p.createVisualShape(
                p.GEOM_BOX,
                halfExtents=[self._block_half_m, self._block_half_m, _BLOCK_HEIGHT_M / 2],
                rgbaColor=pybullet_rgba(color),
                physicsClientId=cid,
            )
            self._block_bodies.append(
                p.createMultiBody(0, -1, shape, [0.0, 0.0, _HIDDEN_Z_M], physicsClientId=cid)
            )
        self._wall_bodies: list[tuple[int, tuple[float, float]]] = []
        for _ in range(wall_count):
            self._wall_bodies.append((-1, (0.0, 0.0)))

    def _set_walls(self, walls: Sequence[Rect]) -> None:
        """Replace the walls (same count as at construction) and their pybullet bodies."""
        if len(walls) != len(self._wall_bodies):
            raise SimError(
                f"{self.name}: expected {len(self._wall_bodies)} walls, got {len(walls)}"
            )
        cid = self._client
        for i, wall in enumerate(walls):
            body, half = self._wall_bodies[i]
            if half != wall.half_xy:
                if body >= 0:
                    p.removeBody(body, physicsClientId=cid)
                shape = p.createVisualShape(
                    p.GEOM_BOX,
                    halfExtents=[wall.half_xy[0], wall.half_xy[1], _WALL_HEIGHT_M / 2],
                    rgbaColor=pybullet_rgba(self._wall_color),
                    physicsClientId=cid,
                )
                body = p.createMultiBody(0, -1, shape, [0.0, 0.0, 0.0], physicsClientId=cid)
                self._wall_bodies[i] = (body, wall.half_xy)
            p.resetBasePositionAndOrientation(
                body,
                [wall.center_xy[0], wall.center_xy[1], _WALL_HEIGHT_M / 2],
                [0.0, 0.0, 0.0, 1.0],
                physicsClientId=cid,
            )
        self._walls = list(walls)
        self._context_image = None

    def _obstacles_for(self, block: int) -> list[tuple[FloatArray, FloatArray]]:
        """Grown boxes that block ``block``'s centre: the walls and the other blocks."""
        margin = (self._block_half_m, self._block_half_m)
        boxes = [wall.expanded(margin) for wall in self._walls]
        size = 2.0 * self._block_half_m
        for other in range(len(self._pos)):
            if other != block:
                c = self._pos[other]
                boxes.append((c - size, c + size))
        return boxes

    def _move_block(self, block: int, delta_xy: FloatArray) -> tuple[FloatArray, bool]:
        """Slide one block by ``delta_xy``; return its displacement and whether it was stopped."""
        start = self._pos[block].copy()
        end, blocked = slide(start, delta_xy, self._limit_m, self._obstacles_for(block))
        self._pos[block] = end
        return end - start, blocked

    def _preview_move(self, block: int, delta_xy: FloatArray) -> FloatArray:
        """The displacement :meth:`_move_block` would give, without moving."""
        start = self._pos[block]
        end, _ = slide(start, delta_xy, self._limit_m, self._obstacles_for(block))
        return end - start

    def _state_problems(self, pos: FloatArray) -> list[str]:
        """Every way the block centres ``pos`` (n, 2) are not a valid scene."""
        problems = []
        for i, c in enumerate(pos):
            if np.any(np.abs(c) > self._limit_m + _TOUCH_TOL_M):
                problems.append(
                    f"block {i} at {c.tolist()} leaves the table (|x|, |y| <= {self._limit_m:g})"
                )
            for j, wall in enumerate(self._walls):
                lo, hi = wall.expanded((self._block_half_m, self._block_half_m))
                if np.all(c > lo + _TOUCH_TOL_M) and np.all(c < hi - _TOUCH_TOL_M):
                    problems.append(f"block {i} at {c.tolist()} overlaps wall {j}")
            for k in range(i + 1, len(pos)):
                gap = np.abs(c - pos[k])
                if np.all(gap < 2.0 * self._block_half_m - _TOUCH_TOL_M):
                    problems.append(
                        f"blocks {i} and {k} overlap at {c.tolist()}, {pos[k].tolist()}"
                    )
        return problems

    def _sample_positions(self, rng: np.random.Generator) -> FloatArray:
        """Uniform random block centres on the table that overlap nothing (rejection)."""
        for _ in range(10_000):
            pos = rng.uniform(-self._limit_m, self._limit_m, size=self._pos.shape)
            if not self._state_problems(pos):
                return pos
        raise SimError(f"{self.name}: could not place the blocks; the table is too crowded")

    # ----------------------------------------------------------------- rendering

    def _render(self, with_blocks: bool) -> ImageArray:
        if self._renderer == "pybullet":
            for body, c in zip(self._block_bodies, self._pos, strict=True):
                z = _BLOCK_HEIGHT_M / 2 if with_blocks else _HIDDEN_Z_M
                p.resetBasePositionAndOrientation(
                    body, [c[0], c[1], z], [0.0, 0.0, 0.0, 1.0], physicsClientId=self._client
                )
            return render_pybullet(self._client, self._camera)
        image = blank(self._camera, TABLE_RGB)
        for wall in self._walls:
            fill_box(image, self._camera, wall.center_xy, wall.half_xy, self._wall_color)
        if with_blocks:
            half = (self._block_half_m, self._block_half_m)
            for c, color in zip(self._pos, self._block_colors, strict=True):
                fill_box(image, self._camera, c, half, color)
        return image

    # ----------------------------------------------------------------- Env

    def observe(self) -> ImageArray:
        """A ``(64, 64, 3)`` uint8 top-down image of the table, walls and blocks."""
        self._check_ready()
        return self._render(with_blocks=True)

    def context(self) -> ImageArray | None:
        """The table and walls without the blocks, or None when the domain has no walls."""
        self._check_ready()
        if not self.has_context:
            return None
        if self._context_image is None:
            self._context_image = self._render(with_blocks=False)
        return self._context_image.copy()

    def get_state(self) -> FloatArray:
        """Block centres ``(x0, y0, x1, y1, ...)`` in metres."""
        self._check_ready()
        return self._pos.ravel().copy()

    def set_state(self, state: npt.ArrayLike) -> None:
        """Place the blocks at the centres in ``state``.

        Raises:
            SimError: If the state is malformed, or a block leaves the table or overlaps a
                wall or another block (every problem is listed).
        """
        self._check_ready()
        pos = self.check_state(state).reshape(self._pos.shape)
        problems = self._state_problems(pos)
        if problems:
            raise SimError(f"{self.name}: invalid state: {'; '.join(problems)}")
        self._pos = pos

    def distance(self, state: npt.ArrayLike, goal: npt.ArrayLike) -> float:
        """L2 distance between the block-centre vectors (paper, Tables I and II)."""
        diff = self.check_state(state) - self.check_state(goal)
        return float(math.sqrt(float(np.dot(diff, diff))))

    def sample_state(self, rng: np.random.Generator) -> FloatArray:
        """Uniform random block centres that overlap nothing in the current scene."""
        self._check_ready()
        return self._sample_positions(rng).ravel()

    def _close(self) -> None:
        p.disconnect(physicsClientId=self._client)
