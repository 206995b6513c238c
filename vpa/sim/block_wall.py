"""block-wall: one green block, one red wall in the way (paper, section "Block-Wall Domain").

Geometry of the Hallucinative Topological Memory code: table 1.6, block 0.24, wall
0.12 × 0.6, displacement ≤ 0.05 per axis. Success: the block within 0.5 of the goal.

Action ``(dx_m, dy_m)``, each clipped to ``±max_offset_m``. The block slides kinematically,
x then y, against the table edges and the wall's box: pushed diagonally into the wall it
slides along the wall instead of entering it (:mod:`vpa.sim.blocks`).

The wall is at ``(wall_x_m, wall_y_m)`` with ``wall_orientation`` (default: vertical, at the
centre) when ``wall="fixed"``; with ``wall="random"`` each reset places it anew, horizontal or
vertical, leaving room for the block to pass between either end and the table edge.
The context image is the table and the wall, without the block.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from vpa.errors import SimError
from vpa.sim.base import FloatArray, require_choice, require_number, require_positive
from vpa.sim.blocks import BlocksEnv, Rect
from vpa.sim.render import IMAGE_SIZE_PX, RENDERERS, Rgb

BLOCK_RGB: Rgb = (40, 180, 60)
"""Colour of the block (green)."""
WALL_RGB: Rgb = (210, 40, 40)
"""Colour of the wall (red)."""

WALL_MODES = ("fixed", "random")
WALL_ORIENTATIONS = ("vertical", "horizontal")
_PASSAGE_BLOCKS = 1.5  # free gap between a random wall and the table edge, in block sizes


@dataclass(frozen=True)
class BlockWallConfig:
    """Parameters of the block-wall domain (``make_env("block-wall", **params)``).

    Attributes:
        wall: ``"fixed"`` (placed by the ``wall_*`` fields) or ``"random"`` (new per reset).
        wall_x_m: Wall centre x when fixed, metres.
        wall_y_m: Wall centre y when fixed, metres.
        wall_orientation: ``"vertical"`` (long side along y) or ``"horizontal"``, when fixed.
        table_size_m: Side of the square table (and of the camera's view), metres.
        block_size_m: Side of the square block, metres.
        wall_thickness_m: Short side of the wall, metres.
        wall_length_m: Long side of the wall, metres.
        max_offset_m: Largest displacement per axis of one action, metres.
        success_threshold_m: Success when the L2 distance to the goal is below this.
        renderer: ``"numpy"`` (fast, default) or ``"pybullet"`` (tiny renderer).
    """

    wall: str = "fixed"
    wall_x_m: float = 0.0
    wall_y_m: float = 0.0
    wall_orientation: str = "vertical"
    table_size_m: float = 1.6
    block_size_m: float = 0.24
    wall_thickness_m: float = 0.12
    wall_length_m: float = 0.6
    max_offset_m: float = 0.05
    success_threshold_m: float = 0.5
    renderer: str = "numpy"

    def __post_init__(self) -> None:
        require_choice("block-wall", "wall", self.wall, WALL_MODES)
        require_choice("block-wall", "wall_orientation", self.wall_orientation, WALL_ORIENTATIONS)
        require_choice("block-wall", "renderer", self.renderer, RENDERERS)
        require_number("block-wall", wall_x_m=self.wall_x_m, wall_y_m=self.wall_y_m)
        require_positive(
            "block-wall",
            table_size_m=self.table_size_m,
            block_size_m=self.block_size_m,
            wall_thickness_m=self.wall_thickness_m,
            wall_length_m=self.wall_length_m,
            max_offset_m=self.max_offset_m,
            success_threshold_m=self.success_threshold_m,
        )
        half = self.fixed_wall.half_xy
        table_half = self.table_size_m / 2
        if abs(self.wall_x_m) + half[0] > table_half or abs(self.wall_y_m) + half[1] > table_half:
            raise SimError(
                f"block-wall: the wall at ({self.wall_x_m}, {self.wall_y_m}) "
                f"({self.wall_orientation}) leaves the {self.table_size_m} m table; move it "
                f"within |x| <= {table_half - half[0]:g}, |y| <= {table_half - half[1]:g}"
            )
        if 2 * self.block_size_m >= self.table_size_m - self.wall_length_m:
            raise SimError(
                f"block-wall: block_size_m={self.block_size_m} leaves no room around a "
                f"{self.wall_length_m} m wall on a {self.table_size_m} m table"
            )

    @property
    def fixed_wall(self) -> Rect:
        """The wall as placed by the ``wall_*`` fields."""
        return _wall_rect(self, self.wall_x_m, self.wall_y_m, self.wall_orientation)


def _wall_rect(cfg: BlockWallConfig, x_m: float, y_m: float, orientation: str) -> Rect:
    thin, long = cfg.wall_thickness_m / 2, cfg.wall_length_m / 2
    half = (thin, long) if orientation == "vertical" else (long, thin)
    return Rect((float(x_m), float(y_m)), half)


class BlockWallEnv(BlocksEnv):
    """One block on a table with a wall; each action displaces the block by a small offset."""

    name = "block-wall"
    image_shape = (IMAGE_SIZE_PX, IMAGE_SIZE_PX, 3)
    action_names = ("dx_m", "dy_m")
    state_names = ("block_x_m", "block_y_m")
    has_context = True

    def __init__(self, config: BlockWallConfig | None = None) -> None:
        """Build the scene in a new pybullet client.

        Args:
            config: Domain parameters; defaults to :class:`BlockWallConfig`'s.
        """
        self.config = config or BlockWallConfig()
        cfg = self.config
        super().__init__(
            table_size_m=cfg.table_size_m,
            block_size_m=cfg.block_size_m,
            block_colors=(BLOCK_RGB,),
            wall_color=WALL_RGB,
            wall_count=1,
            renderer=cfg.renderer,
            success_threshold_m=cfg.success_threshold_m,
        )
        m = cfg.max_offset_m
        self.action_low = np.array([-m, -m], dtype=np.float64)
        self.action_high = np.array([m, m], dtype=np.float64)
        self._wall_orientation = cfg.wall_orientation

    @property
    def wall(self) -> Rect:
        """The current episode's wall."""
        self._check_ready()
        return self._walls[0]

    def _reset_scene(self, rng: np.random.Generator) -> None:
        cfg = self.config
        if cfg.wall == "random":
            orientation = WALL_ORIENTATIONS[int(rng.integers(2))]
            probe = _wall_rect(cfg, 0.0, 0.0, orientation)
            free = cfg.table_size_m / 2 - _PASSAGE_BLOCKS * cfg.block_size_m
            x = rng.uniform(-1.0, 1.0) * max(free - probe.half_xy[0], 0.0)
            y = rng.uniform(-1.0, 1.0) * max(free - probe.half_xy[1], 0.0)
            self._wall_orientation = orientation
            self._set_walls([_wall_rect(cfg, x, y, orientation)])
        else:
            self._wall_orientation = cfg.wall_orientation
            self._set_walls([cfg.fixed_wall])
        self._pos = self._sample_positions(rng)

    def _apply_action(self, action: FloatArray) -> dict[str, Any]:
        moved, blocked = self._move_block(0, action)
        return {"moved_m": moved, "blocked": blocked}

    def params(self) -> dict[str, Any]:
        """The config plus the episode's wall.

        Adds ``wall_center_x_m``, ``wall_center_y_m``, ``wall_half_x_m``, ``wall_half_y_m`` and
        ``wall_pose``, the orientation actually used (``wall_orientation`` only applies to a
        fixed wall).
        """
        self._check_ready()
        wall = self._walls[0]
        return {
            **asdict(self.config),
            "wall_center_x_m": wall.center_xy[0],
            "wall_center_y_m": wall.center_xy[1],
            "wall_half_x_m": wall.half_xy[0],
            "wall_half_y_m": wall.half_xy[1],
            "wall_pose": self._wall_orientation,
        }

    def sample_action(self, rng: np.random.Generator) -> FloatArray:
        """A uniform offset that moves the block (up to 10 tries to avoid a no-op)."""
        self._check_ready()
        m = self.config.max_offset_m
        delta = rng.uniform(-m, m, size=2)
        for _ in range(9):
            if np.max(np.abs(self._preview_move(0, delta))) > 0.1 * m:
                break
            delta = rng.uniform(-m, m, size=2)
        return delta

    def human_move(self, rng: np.random.Generator) -> None:
        """Slide the block by a random offset of the action's size, respecting the wall."""
        self._check_ready()
        m = self.config.max_offset_m
        self._move_block(0, rng.uniform(-m, m, size=2))
