"""The report's figure: success rate per method (with error bars) and plan-vs-execution strips.

Top: one panel per suite, a bar per method, the binomial standard error as error bars and the
paper's success rate as a black tick where it has one. Below: for a few executions (a success
and a failure per suite), the first plan's waypoint images above the executed frames (sampled
at as many steps), the goal image at the end of both rows; runs without a plan (batch RL,
inverse-only) show their executed frames alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vpa.evaluate.executions import Outcome, first_plan_images
from vpa.log.reader import EpisodeReader

if TYPE_CHECKING:
    from vpa.evaluate.report import Report

MAX_WAYPOINTS = 8
_PAD = 2


def _rgb(image: np.ndarray) -> np.ndarray:
    return np.repeat(image, 3, axis=2) if image.shape[2] == 1 else image


def _pick(indices: int, n: int) -> list[int]:
    if indices <= n:
        return list(range(indices))
    return sorted({round(float(x)) for x in np.linspace(0, indices - 1, n)})


def strip_images(path: Path) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray | None]:
    """(plan images, executed frames, goal image) of one execution, for the strip."""
    reader = EpisodeReader(path)
    step, plan = first_plan_images(reader)
    _, frames = reader.frames()
    goal = next(reader.iter_images("/goal/image"), (0, None))[1]
    if not len(frames):
        return [], [], goal
    n = min(MAX_WAYPOINTS, max(len(plan), 2)) if plan else MAX_WAYPOINTS
    plan_sel = [plan[i] for i in _pick(len(plan), n)] if plan else []
    start = max(step, 0)
    exec_sel = [frames[start + i] for i in _pick(len(frames) - start, n)]
    return plan_sel, exec_sel, goal


def _mosaic(rows: list[list[np.ndarray]], size: int) -> np.ndarray:
    width = max(len(r) for r in rows)
    out = np.full((len(rows) * (size + _PAD) + _PAD, width * (size + _PAD) + _PAD, 3), 255,
                  np.uint8)
    for i, row in enumerate(rows):
        for j, img in enumerate(row):
            y, x = _PAD + i * (size + _PAD), _PAD + j * (size + _PAD)
            out[y:y + size, x:x + size] = _rgb(img)[:size, :size]
    return out


def _strip_outcomes(report: Report, n: int) -> list[Outcome]:
    """Executions with a plan: a success and a failure per suite first, by task order."""
    picked: list[Outcome] = []
    for t in report.tables:
        runs = [o for o in report.outcomes if o.suite == t.suite]
        planned = [o for o in runs if o.plans > 0] or runs  # no plans: executions alone
        for want in (True, False):
            hit = next((o for o in planned if o.success == want and o not in picked), None)
            if hit is not None and len(picked) < n:
                picked.append(hit)
    return picked[:n]


def draw_figure(report: Report, path: str | Path, *, strip: int = 3) -> Path:
    """Draw the figure of a report into ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vpa.evaluate import paper

    out = Path(path)
    chosen = _strip_outcomes(report, strip)
    strips = [(o, *strip_images(report.executions.folder / o.file)) for o in chosen]
    strips = [s for s in strips if s[2]]
    n_suites = max(1, len(report.tables))
    rows_of = [0.95 * (2 if s[1] else 1) + 0.3 for s in strips]  # image rows + a title
    fig = plt.figure(figsize=(max(7.0, 3.6 * n_suites), 3.2 + sum(rows_of)))
    grid = fig.add_gridspec(1 + len(strips), n_suites, height_ratios=[3.2, *rows_of])
    for k, t in enumerate(report.tables):
        ax = fig.add_subplot(grid[0, k])
        labels = [r.label for r in t.rows]
        rates = [0.0 if r.success_rate != r.success_rate else r.success_rate for r in t.rows]
        errs = [r.success_std for r in t.rows]
        x = np.arange(len(labels))
        ax.bar(x, rates, yerr=errs, capsize=3, color="#4c78a8")
        for i, label in enumerate(labels):
            pr = paper.paper_row(t.domain, label)
            if pr is not None:
                ax.plot([i - 0.4, i + 0.4], [pr.success_rate] * 2, color="black", lw=2)
        ax.set_xticks(x, labels, rotation=35, ha="right", fontsize=7)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("success rate")
        ax.set_title(f"{t.suite} ({len(t.tasks)} tasks)", fontsize=9)
    if any(paper.paper_row(t.domain, r.label) for t in report.tables for r in t.rows):
        fig.text(0.01, 0.99, "black ticks: the paper", fontsize=7, va="top")
    for i, (o, plan, frames, goal) in enumerate(strips):
        ax = fig.add_subplot(grid[1 + i, :])
        size = frames[0].shape[0]
        rows = [list(plan), list(frames)] if plan else [list(frames)]
        if goal is not None:
            rows = [[*r, goal] for r in rows]
        ax.imshow(_mosaic(rows, size), interpolation="nearest")
        ax.set_axis_off()
        verdict = "success" if o.success else "failure"
        what = "plan (top) vs execution (bottom)" if plan else "execution (no plan)"
        ax.set_title(f"{o.suite} {o.task_id} {o.label}: {what}, goal at the right; "
                     f"{verdict}, final distance {o.final_distance:.3f}", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
