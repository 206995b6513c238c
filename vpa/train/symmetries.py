"""The square's symmetries as data augmentation for the inverse model (ours, not in the paper).

The simulated domains look straight down on a square table centred on the camera axis, world
x to the right of the image and world y up. Mirroring or turning both images of a pair by one
of the square's eight symmetries (the dihedral group D4) gives the pair of the mirrored or
turned world, whose action is the same symmetry applied to every (x, y) part of the action:
a block's push (dx, dy), the rope's grasp and drop points (about the table's centre). The
kinematics are the same in every direction, and the difference image the inverse model reads
cancels what does not move (the wall, the obstacles), so each labelled pair counts eight
times. Which block (two-block's discrete choice) is unchanged.

Why: the inverse model learns from the 2k labelled transitions alone (the paper's setting).
Its held-out action error on two-block was 0.041 against 0.089 for predicting the mean, and
on plans of true frames (``tools/oracle_plans.py``) it reached 86-98% of the suite depending
on the seed; with ``d4``, 100% for both (measured with ``tools/oracle_plans.py``).

    (o, o2), action = apply_d4([o, o2], action, ((0, 1),), generator)  # (dx, dy): entries 0, 1

Shape legend: B batch, C channels, H = W image side, A continuous action entries.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from vpa import domains

SYMMETRIES = ("none", "d4")
"""``none``: the pairs as recorded; ``d4``: each pair turned or mirrored at random."""



def xy_pairs(action_names: Sequence[str]) -> tuple[tuple[int, int], ...] | None:
    """Action entries as (x, y) pairs, e.g. ``("dx_m", "dy_m")`` → ``((0, 1),)``; None when
    the names do not come in such pairs (an ``x`` name followed by the same name with ``y``).
    """
    names = list(action_names)
    if not names or len(names) % 2:
        return None
    pairs = []
    for k in range(0, len(names), 2):
        a, b = names[k], names[k + 1]
        diff = [i for i, (ca, cb) in enumerate(zip(a, b, strict=False)) if ca != cb]
        if len(a) != len(b) or len(diff) != 1 or (a[diff[0]], b[diff[0]]) != ("x", "y"):
            return None
        pairs.append((k, k + 1))
    return tuple(pairs)


def layout_problem(domain: str, action_names: Sequence[str], low: Sequence[float],
                   high: Sequence[float]) -> str | None:
    """Why ``d4`` cannot be used on this data, or None when it can."""
    p = domains.find(domain)
    if p is None or not p.top_down:
        top_down = [n for n, q in domains.PROFILES.items() if q.top_down]
        return (f"symmetries 'd4' needs a simulated domain's top-down camera "
                f"({', '.join(top_down)}); this dataset's domain is {domain!r}")
    pairs = xy_pairs(action_names)
    if pairs is None:
        return (f"symmetries 'd4' needs actions in (x, y) pairs, got {tuple(action_names)}")
    for i, j in pairs:
        bounds = {float(low[i]), float(low[j])}, {float(high[i]), float(high[j])}
        if len(bounds[0]) != 1 or len(bounds[1]) != 1 or float(low[i]) != -float(high[i]):
            return (f"symmetries 'd4' needs the same range centred on 0 for "
                    f"{action_names[i]} and {action_names[j]}, got [{low[i]}, {high[i]}] and "
                    f"[{low[j]}, {high[j]}]")
    return None


def apply_d4(images: Sequence[Tensor], action: Tensor, pairs: Sequence[tuple[int, int]],
             generator: torch.Generator) -> tuple[list[Tensor], Tensor]:
    """Turn or mirror each row's images and action by one of the eight symmetries, drawn
    uniformly (three fair bits per row; see :func:`transform`).

    Args:
        images: tensors (B, C, H, W) with H = W (the observation, the target).
        action: (B, A) continuous actions, env units.
        pairs: the (x, y) entries of ``action`` (:func:`xy_pairs`).
        generator: draws the bits (on the images' device).

    Returns:
        The images and the action, transformed (new tensors).
    """
    bits = torch.rand(action.shape[0], 3, generator=generator, device=action.device) < 0.5
    return transform(images, action, pairs, bits)


def transform(images: Sequence[Tensor], action: Tensor, pairs: Sequence[tuple[int, int]],
              bits: Tensor) -> tuple[list[Tensor], Tensor]:
    """The symmetry of each row given by its bits (B, 3) bool, applied in this order:
    transpose (image rows ↔ columns; (x, y) → (−y, −x)), mirror left-right (x → −x), mirror
    top-bottom (y → −y). Every image of a row gets the same symmetry."""
    out = list(images)
    act = action.clone()
    for k, op in enumerate(("transpose", "flip_x", "flip_y")):
        mask = bits[:, k]
        m4 = mask.view(-1, 1, 1, 1)
        for n, img in enumerate(out):
            moved = (img.transpose(-1, -2) if op == "transpose"
                     else img.flip(-1) if op == "flip_x" else img.flip(-2))
            out[n] = torch.where(m4, moved, img)
        new = act.clone()
        for i, j in pairs:
            if op == "transpose":
                new[:, i], new[:, j] = -act[:, j], -act[:, i]
            elif op == "flip_x":
                new[:, i] = -act[:, i]
            else:
                new[:, j] = -act[:, j]
        act = torch.where(mask.view(-1, 1), new, act)
    return out, act
