"""two-block: two blocks on a 1.5 × 1.5 table, moved one at a time by a small offset.

Paper, section "Two-Block Domain": the task is to move both blocks to goal positions;
success is an L2 distance between the final and goal block positions (a 4-vector) below 0.5.

Action ``(block, dx_m, dy_m)``: ``block`` is clipped to ``[0, 1]`` and selects block 1 when
``>= 0.5`` (block 0 otherwise); the offsets are clipped to ``±max_offset_m``. The block slides
kinematically and stops at the table edge and at the other block (:mod:`vpa.sim.blocks`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from vpa.sim.base import FloatArray, require_choice, require_positive
from vpa.sim.blocks import BlocksEnv
from vpa.sim.render import IMAGE_SIZE_PX, RENDERERS, Rgb

BLOCK_RGBS: tuple[Rgb, Rgb] = ((40, 90, 220), (235, 170, 30))
"""Colours of block 0 (blue) and block 1 (orange)."""


@dataclass(frozen=True)
class TwoBlockConfig:
    """Parameters of the two-block domain (``make_env("two-block", **params)``).

    Attributes:
        table_size_m: Side of the square table (and of the camera's view), metres.
        block_size_m: Side of each square block, metres.
        max_offset_m: Largest displacement per axis of one action, metres.
        success_threshold_m: Success when the L2 distance to the goal is below this.
        renderer: ``"numpy"`` (fast, default) or ``"pybullet"`` (tiny renderer).
    """

    table_size_m: float = 1.5
    block_size_m: float = 0.2
    max_offset_m: float = 0.15
    success_threshold_m: float = 0.5
    renderer: str = "numpy"

    def __post_init__(self) -> None:
        require_positive(
            "two-block",
            table_size_m=self.table_size_m,
            block_size_m=self.block_size_m,
            max_offset_m=self.max_offset_m,
            success_threshold_m=self.success_threshold_m,
        )
        require_choice("two-block", "renderer", self.renderer, RENDERERS)


class TwoBlockEnv(BlocksEnv):
    """Two blocks on a table; each action moves one of them by a small offset."""

    name = "two-block"
    image_shape = (IMAGE_SIZE_PX, IMAGE_SIZE_PX, 3)
    action_names = ("block", "dx_m", "dy_m")
    state_names = ("block0_x_m", "block0_y_m", "block1_x_m", "block1_y_m")
    has_context = False

    def __init__(self, config: TwoBlockConfig | None = None) -> None:
        """Build the scene in a new pybullet client.

        Args:
            config: Domain parameters; defaults to :class:`TwoBlockConfig`'s.
        """
        self.config = config or TwoBlockConfig()
        cfg = self.config
        super().__init__(
            table_size_m=cfg.table_size_m,
            block_size_m=cfg.block_size_m,
            block_colors=BLOCK_RGBS,
            wall_color=(0, 0, 0),
            wall_count=0,
            renderer=cfg.renderer,
            success_threshold_m=cfg.success_threshold_m,
        )
        m = cfg.max_offset_m
        self.action_low = np.array([0.0, -m, -m], dtype=np.float64)
        self.action_high = np.array([1.0, m, m], dtype=np.float64)

    def _reset_scene(self, rng: np.random.Generator) -> None:
        self._pos = self._sample_positions(rng)

    def _apply_action(self, action: FloatArray) -> dict[str, Any]:
        block = int(action[0] >= 0.5)
        moved, blocked = self._move_block(block, action[1:])
        return {"block": block, "moved_m": moved, "blocked": blocked}

    def params(self) -> dict[str, Any]:
        """The config (no per-episode scene parameters in this domain)."""
        return asdict(self.config)

    def sample_action(self, rng: np.random.Generator) -> FloatArray:
        """A random block and a uniform offset that moves it (up to 10 tries to avoid a no-op)."""
        self._check_ready()
        m = self.config.max_offset_m
        action = np.zeros(3, dtype=np.float64)
        for _ in range(10):
            block = int(rng.integers(2))
            delta = rng.uniform(-m, m, size=2)
            action = np.array([float(block), delta[0], delta[1]], dtype=np.float64)
            if np.max(np.abs(self._preview_move(block, delta))) > 0.1 * m:
                break
        return action

    def human_move(self, rng: np.random.Generator) -> None:
        """Slide a random block by a random offset of the action's size, respecting contacts."""
        self._check_ready()
        m = self.config.max_offset_m
        block = int(rng.integers(2))
        self._move_block(block, rng.uniform(-m, m, size=2))
