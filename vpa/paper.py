"""The paper's numbers (Wang et al., RSS 2019, section V), as data: the domain profiles hold them
and the reports print them beside ours.

Table I: two-block, 50 new tasks, success = L2 distance to the goal below 0.5.
Table II: block-wall, 20 start/goal pairs, same success radius.
Rope (dynamic obstacles, section V-C-2): no table; the text reports that about 15 % of the
plans were visually plausible and that the inverse model executed 20 % of those.
Rope (static obstacles): qualitative only (figures), no numbers to compare with.

Each row is keyed by our method label (:mod:`vpa.evaluate.methods`), so a report looks the
paper's row up by the label of its own row.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperRow:
    """One row of a table of the paper.

    Attributes:
        label: our method label (``vpa``, ``vpa:hand``, ``inverse-only``,
            ``batch-rl:positions,real-r,2k`` ...).
        name: the row's name in the paper.
        l2_mean: mean final L2 distance to the goal.
        l2_std: its spread (the paper's ±).
        success_rate: share of tasks within the success radius, in [0, 1].
    """

    label: str
    name: str
    l2_mean: float
    l2_std: float
    success_rate: float


TABLE_I: tuple[PaperRow, ...] = (
    PaperRow("vpa", "VPA (2k)", 0.335, 0.121, 0.90),
    PaperRow("batch-rl:positions,real-r,2k", "Batch RL (positions, real r, 2k)", 0.657, 0.701,
             0.76),
    PaperRow("batch-rl:positions,real-r,30k", "Batch RL (positions, real r, 30k)", 0.675, 0.739,
             0.74),
    PaperRow("batch-rl:image,real-r,2k", "Batch RL (image, real r, 2k)", 1.172, 0.991, 0.16),
    PaperRow("batch-rl:image,real-r,30k", "Batch RL (image, real r, 30k)", 1.186, 0.940, 0.42),
    PaperRow("batch-rl:image,embedded-r,2k", "Batch RL (image, embedded r, 2k)", 1.346, 0.891,
             0.14),
    PaperRow("batch-rl:image,embedded-r,30k", "Batch RL (image, embedded r, 30k)", 1.445, 1.096,
             0.18),
)
"""Table I: two-block."""

TABLE_II: tuple[PaperRow, ...] = (
    PaperRow("inverse-only", "Baseline", 0.459, 0.433, 0.45),
    PaperRow("vpa:hand", "VPA (hand-selected)", 0.083, 0.192, 0.95),
    PaperRow("vpa", "VPA (autoselected plan)", 0.131, 0.242, 0.90),
)
"""Table II: block-wall."""

ROPE_MOVING_PLAUSIBLE = 0.15
"""Rope, dynamic obstacles: share of plans judged visually plausible (section V-C-2)."""
ROPE_MOVING_SUCCESS_OF_PLAUSIBLE = 0.20
"""Rope, dynamic obstacles: share of the plausible plans the inverse model executed."""
