"""Linear interpolation in latent space (Kurutach et al.; paper, III-B and the two-block domain).

The CIGAN's transitions are local Gaussian perturbations, so the straight line from s_start to
s_goal, cut into K equal steps, is (for a well-trained model) a feasible latent plan. Variety
between candidate plans comes from the noise z, held along each plan (paper, block-wall
section: "some are better than others, so we choose only the best one").
"""

from __future__ import annotations

import torch
from torch import Tensor

from vpa.errors import PlanError


def interpolate(start: Tensor, goal: Tensor, transitions: int) -> Tensor:
    """The straight latent path from ``start`` to ``goal`` in ``transitions`` equal steps.

    Args:
        start: (S,) start latent.
        goal: (S,) goal latent.
        transitions: K >= 1.

    Returns:
        (K+1, S): row 0 is ``start`` and row K is ``goal``, exactly.

    Raises:
        PlanError: K < 1.
    """
    if transitions < 1:
        raise PlanError(f"interpolation needs at least 1 transition, got {transitions}")
    w = torch.linspace(0.0, 1.0, transitions + 1, device=start.device, dtype=start.dtype)
    path = start[None] + w[:, None] * (goal - start)[None]  # (K+1, S)
    path[0], path[-1] = start, goal  # exact ends, whatever the rounding in between
    return path
