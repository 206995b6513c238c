"""The main job, ``vpa demo``: the experiment ``experiments/demo.toml``, end to end.

    record (both streams) → build the index → train small CIGAN, inverse model, classifier,
    and the plan tracker (an inverse model on the CIGAN's image pairs, with the square's
    symmetries) → evaluate VPA (graph and interpolated plans, with and without the final
    approach) vs the inverse-only baseline on the block-wall suite → report → .rrd

The best configuration (graph plan + final approach, tracked by the tracker from G's image of
each observation) is the experiment's first method and the demo's headline; the paper's VPA
and the inverse-only baseline stay rows of the table. Every stage is reused when it is done
(:mod:`vpa.experiments.runner`), so a second run takes seconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vpa.experiments.runner import RunResult, run_experiment
from vpa.experiments.spec import load_experiment

DEMO = "demo"
DEMO_RUNS = Path("runs") / DEMO
"""Where ``vpa demo`` runs by default (relative to the working directory)."""


def demo_out(preset: str = "") -> Path:
    """The demo's default run folder (``runs/demo``, ``runs/demo-PRESET``)."""
    return DEMO_RUNS.with_name(f"{DEMO}-{preset}") if preset else DEMO_RUNS


def run_demo(out: str | Path | None = None, *, preset: str = "", sets: Sequence[str] = (),
             record_only: bool = False, progress: bool | None = None) -> RunResult:
    """Run the demo experiment.

    Args:
        out: the run folder (default :func:`demo_out`).
        preset: ``debug`` for seconds instead of minutes ("" : the file's presets).
        sets: ``KEY=VALUE`` overrides of the experiment (``eval.tasks=5``).
        record_only: only record (and index) the dataset.
        progress: progress bars (None: only on a terminal).

    Raises:
        VpaError: any stage failed (its own one-line error).
    """
    exp = load_experiment(DEMO, preset=preset, sets=sets)
    folder = Path(out) if out is not None else demo_out(preset)
    return run_experiment(exp, folder, progress=progress, only_data=record_only)


def headline(result: RunResult) -> list[str]:
    """The lines above the table: the experiment's first method beside the paper's rows."""
    if not result.report.get("json"):
        return []
    import json

    data: dict[str, Any] = json.loads(Path(result.report["json"]).read_text())
    lines = []
    for table in data["tables"]:
        rows = {r["label"]: r for r in table["rows"]}
        best = rows.get(result.methods[0]) if result.methods else None
        if best is None:
            continue
        lines.append(f"{table['suite']}: {best['title']} (`{best['label']}`) succeeds in "
                     f"{best['successes']} of {best['tasks']} tasks "
                     f"({100 * best['success_rate']:.0f}%)")
        for r in table["rows"]:
            if r["paper"] is not None and r["label"] != best["label"]:
                lines.append(f"  {r['paper']['name']} (`{r['label']}`): "
                             f"{100 * r['success_rate']:.0f}% here, "
                             f"{100 * r['paper']['success_rate']:.0f}% in the paper")
    return lines
