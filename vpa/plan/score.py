"""Plan scoring and autoselection (paper, appendix "Plan Autoselection in Block-Wall Domain").

Each transition (o, o') of a generated plan scores

    s(o, o') = (β + c(o, o'))² + α · f(o, o'),   α = 3, β = 1,

where c is the transition classifier's probability that the pair is a feasible one-step move
and f is an object-count check: 1 when both frames hold exactly the expected number of
objects, else 0. The paper's detector is a Mask-RCNN; in our rendered domains OpenCV
connected components are enough: each pixel takes the nearest colour of the domain's palette
(objects, table, obstacles), and the components of each object colour larger than
``min_area_px`` are counted. Expected counts come from the domain (two-block 2 blocks,
block-wall 1 block, rope 1 connected piece); for a domain we do not know, the foreground is
whatever differs from the image's median border colour, and the expected count is the count on
the (real) start image.

A plan's score is the mean over its transitions, so plans of different lengths compare; the
best-scoring candidate is selected. Without a classifier c = 0 for every pair: the score is
then 1 + 3f, the object check alone.

The same palettes serve the graph planner's redraw check (ours, not in the paper):
:func:`redraw_checks` compares a generated frame with the recorded frame it stands for, and
:func:`on_obstacles` finds the recorded frames whose objects lie on a scene's obstacles.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from vpa.domains import Palette
from vpa.plan.config import ALPHA, BETA, MIN_AREA_PX

_FOREGROUND_DIFF = 60  # grey levels from the border colour: foreground, for unknown domains


def _components(mask: np.ndarray, min_area_px: int) -> int:
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return int(np.sum(stats[1:n, cv2.CC_STAT_AREA] >= min_area_px))  # label 0: background


def _labels(images: np.ndarray, palette: Palette) -> np.ndarray:
    """Nearest palette colour of every pixel: uint8 (F, H, W, C) → (F, H, W) indices."""
    colours = np.asarray(palette.objects + palette.others, dtype=np.int32)  # (P, C)
    if colours.shape[1] != images.shape[-1]:
        raise ValueError(f"palette has {colours.shape[1]}-channel colours, the images "
                         f"{images.shape[-1]} channels")
    c = torch.from_numpy(colours).float()  # (P, C)
    pix = torch.from_numpy(np.ascontiguousarray(images)).float()  # (F, H, W, C)
    # argmin_k |p - c_k|^2 = argmin_k (|c_k|^2 - 2 p·c_k), for all frames at once (torch:
    # numpy's matmul with a 3-wide inner dimension is ~5x slower here)
    dist = (c * c).sum(dim=1) - 2.0 * (pix @ c.T)  # (F, H, W, P)
    return dist.argmin(dim=-1).numpy()  # (F, H, W)


def _count(label: np.ndarray, n_objects: int, min_area_px: int) -> int:
    return sum(_components(label == k, min_area_px) for k in range(n_objects))


def _foreground(image: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels far from the image's median border colour (unknown domains)."""
    pix = image.astype(np.int32)
    border = np.concatenate([pix[0], pix[-1], pix[:, 0], pix[:, -1]])  # (4W, C)
    return np.abs(pix - np.median(border, axis=0)).max(axis=2) > _FOREGROUND_DIFF


def count_objects(image: np.ndarray, palette: Palette | None = None,
                  min_area_px: int = MIN_AREA_PX) -> int:
    """Objects in one uint8 (H, W, C) frame: connected components per object colour.

    Args:
        image: the frame.
        palette: the domain's colours; None: foreground = far from the median border colour.
        min_area_px: smaller components are noise.

    Returns:
        The number of components of at least ``min_area_px`` pixels (8-connectivity).
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = img[:, :, None]
    if palette is None:
        return _components(_foreground(img), min_area_px)
    return _count(_labels(img[None], palette)[0], len(palette.objects), min_area_px)


def expected_objects(palette: Palette | None, start_image: np.ndarray,
                     min_area_px: int = MIN_AREA_PX) -> tuple[Palette | None, int]:
    """The palette (:attr:`vpa.domains.DomainProfile.palette`) and the object count a frame
    should hold.

    A known domain's palette gives the count; without one (a domain vpa does not know) the
    count is the one found on the (real) start image.
    """
    if palette is not None:
        return palette, palette.expected
    return None, count_objects(start_image, None, min_area_px)


def object_checks(frames: np.ndarray, palette: Palette | None, expected: int,
                  min_area_px: int = MIN_AREA_PX) -> np.ndarray:
    """f for each transition of each plan: uint8 (N, K+1, H, W, C) → (N, K) in {0, 1}."""
    n, k1 = frames.shape[:2]
    flat = frames.reshape(n * k1, *frames.shape[2:])  # (F, H, W, C)
    if palette is None:
        counts = [count_objects(f, None, min_area_px) for f in flat]
    else:
        labels = _labels(flat, palette)  # (F, H, W), all frames at once
        counts = [_count(lab, len(palette.objects), min_area_px) for lab in labels]
    ok = (np.asarray(counts) == expected).astype(np.float64).reshape(n, k1)  # (N, K+1)
    return ok[:, :-1] * ok[:, 1:]  # both frames of the pair


REDRAW_MIN_AREA_PX = 3
"""Components of at least this many pixels count in the redraw check: a recorded frame holds
no specks, so a small one G draws is already a piece broken off (the rope's plausibility check
counts pieces from 3 pixels too)."""
REDRAW_AREA_TOLERANCE = 0.3
"""A redrawn object's area may differ from the recorded one's by this share (the rope's
plausibility check allows the same, :mod:`vpa.plan.checks`)."""


def _objects(label: np.ndarray, n_objects: int, min_area_px: int) -> list[tuple[int, int]]:
    """(components, pixels) of each object colour of one label image."""
    return [(_components(label == k, min_area_px), int((label == k).sum()))
            for k in range(n_objects)]


def redraw_checks(generated: np.ndarray, recorded: np.ndarray, palette: Palette | None,
                  min_area_px: int = REDRAW_MIN_AREA_PX,
                  tolerance: float = REDRAW_AREA_TOLERANCE) -> np.ndarray:
    """Whether each generated frame draws the objects of the recorded frame it stands for.

    For each object colour of the palette (the foreground, for an unknown domain) the
    generated frame holds as many components of at least ``min_area_px`` pixels as the
    recorded one, and as many pixels within ``tolerance``. Used by the graph planner's
    redraw check (:mod:`vpa.plan.graph`): a graph node is a recorded frame, so what G draws
    for it can be compared with the frame itself.

    Args:
        generated: uint8 (F, H, W, C) frames drawn by G.
        recorded: uint8 (F, H, W, C) the frames they stand for.
        palette: the domain's colours, or None.
        min_area_px: smaller components are noise.
        tolerance: relative pixel-count deviation allowed.

    Returns:
        (F,) bool.
    """
    gen, rec = np.asarray(generated), np.asarray(recorded)
    if gen.shape != rec.shape:
        raise ValueError(f"generated frames {gen.shape} and recorded frames {rec.shape} differ")
    if palette is None:
        def fg(image: np.ndarray) -> list[tuple[int, int]]:
            mask = _foreground(image)
            return [(_components(mask, min_area_px), int(mask.sum()))]

        pairs = [(fg(g), fg(r)) for g, r in zip(gen, rec, strict=True)]
    else:
        n = len(palette.objects)
        lg, lr = _labels(gen, palette), _labels(rec, palette)  # (F, H, W) each
        pairs = [(_objects(a, n, min_area_px), _objects(b, n, min_area_px))
                 for a, b in zip(lg, lr, strict=True)]
    out = np.empty(len(pairs), dtype=bool)
    for i, (drawn, real) in enumerate(pairs):
        out[i] = all(cg == cr and abs(pg - pr) <= tolerance * pr
                     for (cg, pg), (cr, pr) in zip(drawn, real, strict=True))
    return out


OBSTACLE_ALLOWED_PX = 2
OBSTACLE_ALLOWED_SHARE = 0.05
"""An object may touch an obstacle by this many pixels, or this share of its own pixels (the
rope's plausibility check allows the same, the obstacle eroded by one pixel)."""
_MASK_BATCH = 2048


def on_obstacles(frames: np.ndarray, context: np.ndarray, palette: Palette,
                 rows: np.ndarray | None = None) -> np.ndarray:
    """Whether the objects of each frame lie on the obstacles of a context image.

    Used by the graph planner's redraw check on a C3IGAN's scene: a graph node is a frame
    recorded among other obstacles, and one whose object lies on this scene's obstacles is a
    state the scene does not allow.

    Args:
        frames: uint8 (N, H, W, C), e.g. a dataset's memory-mapped frame cache (read in
            chunks, never whole).
        context: uint8 (H, W, C) the obstacles alone.
        palette: the domain's colours; without ``obstacles`` nothing is on one.
        rows: (F,) the frames to check (None: all of them).

    Returns:
        (F,) bool: more than ``max(OBSTACLE_ALLOWED_PX, OBSTACLE_ALLOWED_SHARE * object
        pixels)`` object pixels on the obstacles (eroded by one pixel, so edges do not count).
    """
    rows = np.arange(len(frames)) if rows is None else np.asarray(rows)
    out = np.zeros(len(rows), dtype=bool)
    if not palette.obstacles:
        return out
    ctx = np.asarray(context)
    if ctx.ndim == 2:
        ctx = ctx[:, :, None]
    kinds = [len(palette.objects) + palette.others.index(c) for c in palette.obstacles]
    raw = np.isin(_labels(ctx[None], palette)[0], kinds).astype(np.uint8)
    blocked = cv2.erode(raw, np.ones((3, 3), np.uint8)).astype(bool)  # (H, W)
    if not blocked.any():
        return out
    n = len(palette.objects)
    for lo in range(0, len(rows), _MASK_BATCH):
        chunk = np.asarray(frames[rows[lo:lo + _MASK_BATCH]])
        objects = _labels(chunk, palette) < n  # (B, H, W)
        on = (objects & blocked).sum(axis=(1, 2))
        out[lo:lo + len(on)] = on > np.maximum(OBSTACLE_ALLOWED_PX,
                                               OBSTACLE_ALLOWED_SHARE * objects.sum(axis=(1, 2)))
    return out


def transition_scores(c: np.ndarray, f: np.ndarray, alpha: float = ALPHA,
                      beta: float = BETA) -> np.ndarray:
    """(β + c)² + α·f, elementwise."""
    return (beta + np.asarray(c, dtype=np.float64)) ** 2 + alpha * np.asarray(f, np.float64)


def select(scores: np.ndarray, rule: str) -> int:
    """Index of the candidate to execute: ``auto`` (best score), ``first``, ``index:K``.

    Raises:
        ValueError: an unknown rule, or K out of range.
    """
    if rule == "auto":
        return int(np.argmax(scores))
    if rule == "first":
        return 0
    if rule.startswith("index:") and rule[6:].isdigit():
        k = int(rule[6:])
        if k >= len(scores):
            raise ValueError(f"select {rule!r}: only {len(scores)} candidate plan(s), "
                             f"indices 0..{len(scores) - 1}")
        return k
    raise ValueError(f"select {rule!r} is not 'auto', 'first' or 'index:K'")
