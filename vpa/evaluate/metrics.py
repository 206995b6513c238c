"""The paper's metrics over outcomes: final L2 to the goal and success rate, per method.

Definitions (every number of a report comes from these):

- **final distance**: the domain's distance (:meth:`vpa.sim.Env.distance`; blocks: the L2
  norm over block positions, rope: the mean per-link distance) between the final state and
  the goal, as logged by the ``done`` event. Reported as mean ± standard deviation over
  tasks (population std, ddof = 0), as the paper's "L2 distance" column.
- **success rate**: share of tasks whose final distance is below the domain's radius (two-
  block and block-wall: 0.5). Its spread: the binomial standard error sqrt(p (1 - p) / n)
  and a 95 % percentile bootstrap interval (2,000 resamples, seed 0: deterministic).
- **hand-selected** (``vpa:hand``): per task, among the candidate executions (``select =
  index:K``), the one with the smallest final distance (ties: the smallest K) — the paper's
  "single best hand-selected plan"; all candidates stay in the log, the chosen K is listed.
- **plausible** (rope): the first plan passes the image checks of
  :mod:`vpa.plan.checks`; **success of plausible**: success rate among the tasks
  whose plan is plausible (the paper's "from the visually correct plans ... 20 %").
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from vpa.evaluate.executions import Outcome

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0


def binomial_std(successes: int, n: int) -> float:
    """Standard error of a success rate: sqrt(p (1 - p) / n) (0 when n = 0)."""
    if n <= 0:
        return 0.0
    p = successes / n
    return math.sqrt(p * (1.0 - p) / n)


def bootstrap_ci(values: Sequence[float] | np.ndarray, level: float = 0.95,
                 resamples: int = BOOTSTRAP_RESAMPLES,
                 seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (deterministic for a seed)."""
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        return (math.nan, math.nan)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, size=(resamples, x.size))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return (float(lo), float(hi))


@dataclass(frozen=True)
class Summary:
    """The metrics of one method on one suite.

    Attributes:
        label: the method's row label.
        tasks: tasks counted (one outcome each).
        successes: tasks that ended within the success radius.
        success_rate / success_std / success_ci95: the rate, its binomial standard error, a
            bootstrap 95 % interval.
        l2_mean / l2_std: final distance, mean and population std.
        steps_mean: mean steps executed.
        seconds_mean: mean wall time per execution.
        incomplete: outcomes without a ``done`` event.
        plans_checked / plausible / plausible_rate / success_of_plausible /
            successes_of_plausible: rope plan plausibility (0 / None when not checked).
    """

    label: str
    tasks: int
    successes: int
    success_rate: float
    success_std: float
    success_ci95: tuple[float, float]
    l2_mean: float
    l2_std: float
    steps_mean: float
    seconds_mean: float
    incomplete: int
    plans_checked: int = 0
    plausible: int = 0
    plausible_rate: float | None = None
    successes_of_plausible: int = 0
    success_of_plausible: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-able (NaN as None)."""
        out = asdict(self)
        out["success_ci95"] = [_finite(v) for v in self.success_ci95]
        for k in ("l2_mean", "l2_std", "steps_mean", "seconds_mean"):
            out[k] = _finite(out[k])
        return out


def _finite(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def summarize(label: str, outcomes: Sequence[Outcome]) -> Summary:
    """The metrics of one row: one outcome per task."""
    n = len(outcomes)
    wins = sum(o.success for o in outcomes)
    d = np.array([o.final_distance for o in outcomes], dtype=np.float64)
    d = d[np.isfinite(d)]
    checked = [o for o in outcomes if o.plan_check is not None]
    good = [o for o in checked if o.plausible]
    return Summary(
        label=label, tasks=n, successes=wins, success_rate=wins / n if n else math.nan,
        success_std=binomial_std(wins, n),
        success_ci95=bootstrap_ci([float(o.success) for o in outcomes]),
        l2_mean=float(d.mean()) if d.size else math.nan,
        l2_std=float(d.std()) if d.size else math.nan,
        steps_mean=float(np.mean([o.steps for o in outcomes])) if n else math.nan,
        seconds_mean=float(np.mean([o.seconds for o in outcomes])) if n else math.nan,
        incomplete=sum(not o.complete for o in outcomes),
        plans_checked=len(checked), plausible=len(good),
        plausible_rate=len(good) / len(checked) if checked else None,
        successes_of_plausible=sum(o.success for o in good),
        success_of_plausible=sum(o.success for o in good) / len(good) if good else None)


def best_candidates(outcomes: Iterable[Outcome]) -> dict[str, Outcome]:
    """Per task, the hand-selected candidate: smallest final distance, then smallest K."""
    best: dict[str, Outcome] = {}
    for o in outcomes:
        cur = best.get(o.task_id)
        key = (_nan_last(o.final_distance), o.candidate, o.episode_id)
        if cur is None or key < (_nan_last(cur.final_distance), cur.candidate, cur.episode_id):
            best[o.task_id] = o
    return best


def _nan_last(x: float) -> float:
    return x if math.isfinite(x) else math.inf


def rows_of(outcomes: Iterable[Outcome]) -> dict[str, list[Outcome]]:
    """One outcome per task for every label, hand-selection resolved.

    A label's outcomes per task: candidates (K >= 0) reduce to the best one; otherwise the
    last episode of the task (a task executed twice with one method counts once).
    """
    by_label: dict[str, dict[str, list[Outcome]]] = defaultdict(lambda: defaultdict(list))
    for o in outcomes:
        by_label[o.label][o.task_id].append(o)
    out: dict[str, list[Outcome]] = {}
    for label, tasks in by_label.items():
        chosen = []
        for task_id in sorted(tasks):
            group = tasks[task_id]
            if any(o.candidate >= 0 for o in group):
                chosen.append(best_candidates(o for o in group if o.candidate >= 0)[task_id])
            else:
                chosen.append(sorted(group, key=lambda o: o.episode_id)[-1])
        out[label] = chosen
    return out
