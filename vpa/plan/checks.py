"""Plan plausibility for the rope, measured on the plan images (paper, section V-C-2).

The paper judged plans by eye ("visually plausible ... the rope breaking and reconnecting
somewhere else" was a common failure). Here a plan is plausible when every waypoint image
passes three checks against the images of the episode itself:

- **one piece**: the rope pixels form one connected component (8-connectivity), ignoring
  specks smaller than ``min_piece_px``, and that component holds at least
  ``min_main_share`` of the rope pixels;
- **clear of obstacles**: at most ``max(max_overlap_px, max_overlap_share * rope pixels)``
  rope pixels lie on an obstacle of the context image (the obstacles alone), the obstacle
  mask eroded by one pixel so that edges do not count;
- **the rope's length**: the rope's pixel count is within ``length_tolerance`` of the start
  observation's (the rope has a fixed thickness, so its area measures its length).

Images are one-channel, rope 255, obstacles 128, background 0 (:mod:`vpa.sim.rope`); a
generated image is thresholded halfway between the obstacle and rope levels.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import numpy as np

ROPE_THRESHOLD = 191
"""A pixel is rope above this level (halfway between obstacle 128 and rope 255)."""
OBSTACLE_THRESHOLD = 64
"""A context pixel is an obstacle above this level (halfway between 0 and 128)."""


@dataclass(frozen=True)
class PlausibilityConfig:
    """Tolerances of the plausibility checks.

    Attributes:
        min_piece_px: components smaller than this are specks, not pieces of rope.
        min_main_share: the largest component holds at least this share of rope pixels.
        max_overlap_share: rope pixels on an obstacle, as a share of the rope's pixels.
        max_overlap_px: rope pixels on an obstacle always allowed (small ropes, rounding).
        length_tolerance: relative deviation of the rope's pixel count from the start's.
    """

    min_piece_px: int = 3
    min_main_share: float = 0.9
    max_overlap_share: float = 0.05
    max_overlap_px: int = 2
    length_tolerance: float = 0.3


@dataclass(frozen=True)
class WaypointCheck:
    """The checks of one plan image.

    Attributes:
        rope_px: rope pixels.
        pieces: connected components of at least ``min_piece_px`` pixels.
        main_share: share of rope pixels in the largest component.
        overlap_px: rope pixels on an obstacle.
        length_ratio: ``rope_px`` over the start observation's rope pixels.
        connected / clear / length_ok: the three verdicts.
    """

    rope_px: int
    pieces: int
    main_share: float
    overlap_px: int
    length_ratio: float
    connected: bool
    clear: bool
    length_ok: bool

    @property
    def plausible(self) -> bool:
        """All three checks hold."""
        return self.connected and self.clear and self.length_ok


@dataclass(frozen=True)
class PlanCheck:
    """The checks of one plan (all its waypoint images).

    Attributes:
        waypoints: per image.
        reference_px: rope pixels of the start observation.
    """

    waypoints: tuple[WaypointCheck, ...]
    reference_px: int
    failures: tuple[str, ...] = field(default=())

    @property
    def plausible(self) -> bool:
        """Every waypoint passes (a plan without images is not plausible)."""
        return bool(self.waypoints) and all(w.plausible for w in self.waypoints)

    @property
    def connected(self) -> bool:
        """Every waypoint is one piece of rope."""
        return bool(self.waypoints) and all(w.connected for w in self.waypoints)

    @property
    def clear(self) -> bool:
        """No waypoint puts the rope on an obstacle."""
        return bool(self.waypoints) and all(w.clear for w in self.waypoints)

    @property
    def length_ok(self) -> bool:
        """Every waypoint keeps the rope's length."""
        return bool(self.waypoints) and all(w.length_ok for w in self.waypoints)

    def summary(self) -> dict[str, Any]:
        """JSON-able verdicts (the per-waypoint numbers are left out)."""
        return {"plausible": self.plausible, "connected": self.connected, "clear": self.clear,
                "length_ok": self.length_ok, "waypoints": len(self.waypoints),
                "reference_px": self.reference_px,
                "min_length_ratio": min((w.length_ratio for w in self.waypoints), default=0.0),
                "max_length_ratio": max((w.length_ratio for w in self.waypoints), default=0.0),
                "max_overlap_px": max((w.overlap_px for w in self.waypoints), default=0),
                "max_pieces": max((w.pieces for w in self.waypoints), default=0)}

    def to_dict(self) -> dict[str, Any]:
        """Everything, JSON-able."""
        return {**self.summary(), "per_waypoint": [asdict(w) for w in self.waypoints]}


def _gray(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 from (H, W), (H, W, 1) or (H, W, 3) (the max over channels)."""
    a = np.asarray(image)
    if a.ndim == 3:
        a = a.max(axis=2)
    return a.astype(np.uint8, copy=False)


def rope_mask(image: np.ndarray) -> np.ndarray:
    """(H, W) bool: the rope's pixels."""
    return _gray(image) > ROPE_THRESHOLD


def obstacle_mask(context: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: obstacle pixels of the context image, eroded by one pixel."""
    if context is None:
        return np.zeros(shape, dtype=bool)
    raw = (_gray(context) > OBSTACLE_THRESHOLD).astype(np.uint8)
    return cv2.erode(raw, np.ones((3, 3), np.uint8)).astype(bool)


def check_waypoint(image: np.ndarray, obstacles: np.ndarray, reference_px: int,
                   config: PlausibilityConfig = PlausibilityConfig()) -> WaypointCheck:
    """The three checks of one plan image.

    Args:
        image: the plan image (one channel, or three: their max is used).
        obstacles: the obstacle mask (:func:`obstacle_mask`).
        reference_px: rope pixels of the start observation.
        config: tolerances.
    """
    rope = rope_mask(image)
    total = int(rope.sum())
    if total:
        n, labels = cv2.connectedComponents(rope.astype(np.uint8), connectivity=8)
        sizes = np.bincount(labels.ravel(), minlength=n)[1:]  # (n - 1,) drop the background
        pieces = int((sizes >= config.min_piece_px).sum())
        main_share = float(sizes.max()) / total
    else:
        pieces, main_share = 0, 0.0
    # The rope on an obstacle: in a C3IGAN image the generated rope is added to the context,
    # so a rope drawn through an obstacle shows as rope-level pixels inside the obstacle.
    overlap = int((rope & obstacles).sum())
    ratio = total / reference_px if reference_px else 0.0
    return WaypointCheck(
        rope_px=total, pieces=pieces, main_share=main_share, overlap_px=overlap,
        length_ratio=ratio,
        connected=pieces == 1 and main_share >= config.min_main_share,
        clear=overlap <= max(config.max_overlap_px, config.max_overlap_share * total),
        length_ok=reference_px > 0 and abs(ratio - 1.0) <= config.length_tolerance)


def check_plan(images: list[np.ndarray] | np.ndarray, start: np.ndarray,
               context: np.ndarray | None,
               config: PlausibilityConfig = PlausibilityConfig()) -> PlanCheck:
    """Check every waypoint image of a plan.

    Args:
        images: the plan's waypoint images, in order.
        start: the start observation (its rope sets the reference length).
        context: the obstacles alone (None: no obstacle check can fail).
        config: tolerances.

    Returns:
        The per-waypoint checks; ``plausible`` when all of them pass.
    """
    reference = int(rope_mask(start).sum())
    shape = _gray(start).shape
    obstacles = obstacle_mask(context, (int(shape[0]), int(shape[1])))
    checks = tuple(check_waypoint(img, obstacles, reference, config) for img in images)
    failures = []
    for i, w in enumerate(checks):
        why = [name for name, ok in (("pieces", w.connected), ("obstacle", w.clear),
                                     ("length", w.length_ok)) if not ok]
        if why:
            failures.append(f"waypoint {i}: {'/'.join(why)}")
    return PlanCheck(checks, reference, tuple(failures))
