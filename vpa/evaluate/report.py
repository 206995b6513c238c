"""The evaluation report: every table computed from the execution episodes alone.

    report = build_report("runs/bw")            # reads runs/bw/executions/*.mcap
    paths = write_report(report, "runs/bw")     # vpa.evaluate.report_files: .json .md .png
    print(report.markdown())

Event-sourced: the report is a projection of the episodes. Delete ``report.*`` and rebuild
it: ``report.json`` comes out byte-identical on the same machine and commit (no clock, no
randomness: the bootstrap is seeded; numbers are rounded to 6 decimals). Every report records
where it was computed: the machine (:func:`machine_facts`: CPU model, torch version and
threads) and the git commit of the code (:func:`git_commit`, when it runs from a checkout).
The paper's numbers stand beside ours (:mod:`vpa.evaluate.paper`); metric definitions are in
:mod:`vpa.evaluate.metrics`.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vpa import __version__
from vpa.domains import find as find_profile
from vpa.errors import DatasetError
from vpa.evaluate import paper
from vpa.evaluate.executions import RAN_WITH, Executions, Outcome, read_outcomes
from vpa.evaluate.methods import (
    BATCH_RL,
    INVERSE_ONLY,
    VPA,
    VPA_FIRST,
    VPA_HAND,
    title,
)
from vpa.evaluate.metrics import Summary, rows_of, summarize
from vpa.log.dataset import list_episodes, list_partials

REPORT_FORMAT = "vpa-report-1"
EXECUTIONS_DIR = "executions"
REPORT_JSON = "report.json"
REPORT_MD = "report.md"
REPORT_PNG = "report.png"
_ORDER = (VPA, VPA_HAND, VPA_FIRST, INVERSE_ONLY)


@dataclass
class SuiteTable:
    """The tables of one suite.

    Attributes:
        suite / domain: what was evaluated.
        tasks: task ids with at least one execution.
        rows: one summary per method label, in table order.
        hand_selected: per task, the chosen candidate of ``vpa:hand`` (K, episode id, of N).
    """

    suite: str
    domain: str
    tasks: list[str]
    rows: list[Summary]
    hand_selected: dict[str, dict[str, Any]] = field(default_factory=dict)
    outcomes: list[Outcome] = field(default_factory=list, repr=False)

    def ran_with(self) -> dict[str, dict[str, list[Any]]]:
        """Per label (table order), each :data:`RAN_WITH` setting's distinct values."""
        out: dict[str, dict[str, list[Any]]] = {}
        for r in self.rows:
            values: dict[str, list[Any]] = {}
            for o in self.outcomes:
                if o.label != r.label:
                    continue
                for k in RAN_WITH:
                    if k in o.details and o.details[k] not in values.setdefault(k, []):
                        values[k].append(o.details[k])
            values = {k: v for k, v in values.items() if v}
            if values:
                out[r.label] = values
        return out

    def paper_row(self, label: str) -> paper.PaperRow | None:
        """The paper's row for ``label`` in this suite's domain."""
        return paper.paper_row(self.domain, label)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able, with the paper's numbers beside each row."""
        rows = []
        for r in self.rows:
            pr = self.paper_row(r.label)
            rows.append({**r.to_dict(), "title": title(r.label),
                         "paper": None if pr is None else {
                             "name": pr.name, "l2_mean": pr.l2_mean, "l2_std": pr.l2_std,
                             "success_rate": pr.success_rate}})
        out: dict[str, Any] = {"suite": self.suite, "domain": self.domain,
                               "tasks": len(self.tasks), "task_ids": self.tasks, "rows": rows,
                               "hand_selected": self.hand_selected,
                               "ran_with": self.ran_with(),
                               "paper_table": paper.TABLE_NAMES.get(self.domain)}
        rope = _paper_rope(self.domain)
        if rope is not None:
            out["paper_rope"] = {"plausible_rate": rope[0], "success_of_plausible": rope[1]}
        return out


def _paper_rope(domain: str) -> tuple[float, float] | None:
    """The paper's (plausible-plan rate, success of plausible plans) for a domain, if it
    reports them (its profile's ``paper_notes``)."""
    prof = find_profile(domain)
    notes = prof.paper_notes if prof is not None else {}
    if "plausible_plans" not in notes:
        return None
    return notes["plausible_plans"], notes["success_of_plausible"]


@dataclass
class Report:
    """Every table of an evaluation run.

    Attributes:
        run: the run folder.
        executions: the outcomes read, what was skipped, the partials.
        tables: one per suite, sorted by suite name.
    """

    run: Path
    executions: Executions
    tables: list[SuiteTable]

    @property
    def outcomes(self) -> list[Outcome]:
        """Every outcome read."""
        return self.executions.outcomes

    def table(self, suite: str) -> SuiteTable:
        """The table of ``suite``.

        Raises:
            KeyError: no execution of that suite.
        """
        for t in self.tables:
            if t.suite == suite:
                return t
        raise KeyError(f"no executions of suite {suite!r}; suites: "
                       f"{[t.suite for t in self.tables]}")

    def row(self, suite: str, label: str) -> Summary:
        """The summary of ``label`` in ``suite``.

        Raises:
            KeyError: no such row.
        """
        for r in self.table(suite).rows:
            if r.label == label:
                return r
        raise KeyError(f"{suite}: no row {label!r}")

    @property
    def warnings(self) -> list[str]:
        """What a reader of the tables should know."""
        out = [f"skipped {s}" for s in self.executions.skipped]
        if self.executions.partials:
            out.append(f"{len(self.executions.partials)} unfinished execution(s) (.partial) not "
                       f"counted, e.g. {self.executions.partials[0]}")
        for t in self.tables:
            for r in t.rows:
                if r.incomplete:
                    out.append(f"{t.suite} {r.label}: {r.incomplete} execution(s) without a "
                               "'done' event (counted with their last distance)")
        for o in self.outcomes:
            want = _requested(o.label)
            got = o.details.get("transitions")
            if want and isinstance(got, int) and got < want:
                out.append(f"{o.suite} {o.label}: trained on {got} labelled transitions, fewer "
                           f"than the {want} its name asks for (the dataset has "
                           f"{o.details.get('available_transitions')})")
        return sorted(set(out))

    def to_dict(self) -> dict[str, Any]:
        """The whole report, JSON-able and deterministic."""
        return _rounded({
            "format": REPORT_FORMAT, "vpa_version": __version__, "run": self.run.name,
            "machine": machine_facts(), "commit": git_commit(),
            "executions": len(self.outcomes), "executions_sha256": self.executions.sha256,
            "tables": [t.to_dict() for t in self.tables],
            "outcomes": [o.to_dict() for o in self.outcomes],
            "warnings": self.warnings})

    def to_json(self) -> str:
        """``report.json`` text."""
        return json.dumps(self.to_dict(), indent=1, sort_keys=True, allow_nan=False) + "\n"

    def markdown(self) -> str:
        """The tables as Markdown, the paper's numbers beside ours."""
        lines = [f"# Evaluation: {self.run.name}", "",
                 f"{len(self.outcomes)} execution episodes in `{self.executions.folder}` "
                 f"(sha256 `{self.executions.sha256[:12]}`); every number below is computed "
                 "from them (`vpa report` rebuilds it).", "", provenance_line(), ""]
        for t in self.tables:
            lines += _suite_markdown(t)
        if self.warnings:
            lines += ["## Warnings", ""] + [f"- {w}" for w in self.warnings] + [""]
        return "\n".join(lines)


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_facts() -> dict[str, Any]:
    """Where a report was computed: CPU model and cores, torch version and threads, Python."""
    import torch

    return {"cpu": _cpu_model(), "cores": os.cpu_count(), "torch": torch.__version__,
            "threads": torch.get_num_threads(), "python": platform.python_version(),
            "system": platform.system()}


def git_commit() -> dict[str, Any] | None:
    """The git commit of the running code (``sha``, ``dirty``: tracked files changed since),
    or None when it does not run from a git checkout."""
    here = Path(__file__).resolve().parent

    def git(*args: str) -> str:
        done = subprocess.run(["git", "-C", str(here), *args], capture_output=True, text=True,
                              timeout=30, check=True)
        return done.stdout.strip()

    try:
        sha = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return None
    return {"sha": sha, "dirty": dirty}


def provenance_line() -> str:
    """One Markdown line: the commit and the machine a report was computed on."""
    commit = git_commit()
    m = machine_facts()
    at = ("outside a git checkout" if commit is None else
          f"at commit `{commit['sha'][:12]}`" + (" (with uncommitted changes)"
                                                 if commit["dirty"] else ""))
    return (f"Computed {at} on {m['cpu']} ({m['cores']} cores), torch {m['torch']}, "
            f"{m['threads']} thread(s).")


def _requested(label: str) -> int:
    if not label.startswith(f"{BATCH_RL}:"):
        return 0
    from vpa.baselines.batch_rl import BatchRLVariant
    from vpa.errors import SpecError

    try:
        return BatchRLVariant.parse(label).max_transitions
    except SpecError:
        return 0


def _rounded(obj: Any) -> Any:
    if isinstance(obj, float):
        return None if not math.isfinite(obj) else round(obj, 6)
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_rounded(v) for v in obj]
    return obj


def _pct(x: float | None) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{100 * x:.0f}%"


def _l2(mean: float, std: float) -> str:
    return "–" if not math.isfinite(mean) else f"{mean:.3f} ± {std:.3f}"


def _suite_markdown(t: SuiteTable) -> list[str]:
    table_name = paper.TABLE_NAMES.get(t.domain)
    head = f"## {t.suite} ({t.domain}, {len(t.tasks)} tasks)"
    lines = [head + (f" — the paper's {table_name}" if table_name else ""), ""]
    lines += ["| Method | Label | Tasks | L2 distance | Success | Paper: L2 | Paper: success |",
              "|---|---|--:|---|---|---|---|"]
    for r in t.rows:
        pr = t.paper_row(r.label)
        name = pr.name if pr is not None else title(r.label)
        ours_s = f"{_pct(r.success_rate)} ± {100 * r.success_std:.0f}%"
        lines.append(f"| {name} | `{r.label}` | {r.tasks} | {_l2(r.l2_mean, r.l2_std)} | "
                     f"{ours_s} | {_l2(pr.l2_mean, pr.l2_std) if pr else '–'} | "
                     f"{_pct(pr.success_rate) if pr else '–'} |")
    lines.append("")
    lines.append("L2: final distance to the goal, mean ± std over tasks; success: share within "
                 "the domain's radius ± binomial standard error.")
    lines.append("")
    checked = [r for r in t.rows if r.plans_checked]
    if checked:
        rope = _paper_rope(t.domain)
        lines += ["| Method | Plans checked | Plausible | Success of plausible |"
                  + (" Paper: plausible | Paper: success of plausible |" if rope else ""),
                  "|---|--:|---|---|" + ("---|---|" if rope else "")]
        for r in checked:
            extra = f" {_pct(rope[0])} | {_pct(rope[1])} |" if rope else ""
            lines.append(f"| {title(r.label)} | {r.plans_checked} | "
                         f"{_pct(r.plausible_rate)} ({r.plausible}) | "
                         f"{_pct(r.success_of_plausible)} ({r.successes_of_plausible}) |{extra}")
        lines += ["", "Plausible: the first plan's images keep the rope in one piece, off the "
                  "obstacles and at its length (`vpa.plan.checks`).", ""]
    ran = t.ran_with()
    if ran:
        keys = [k for k in RAN_WITH if any(k in v for v in ran.values())]
        lines += ["How the executions ran (from each episode; `/` separates values that "
                  "differ between its executions):", "",
                  "| Label | " + " | ".join(k.replace("_", " ") for k in keys) + " |",
                  "|---|" + "---|" * len(keys)]
        for label, values in ran.items():
            lines.append(f"| `{label}` | " + " | ".join(
                " / ".join(str(v) for v in values.get(k, [])) or "–" for k in keys) + " |")
        lines.append("")
    if t.hand_selected:
        chosen = ", ".join(f"{task}: K={v['candidate']} of {v['candidates']}"
                           for task, v in sorted(t.hand_selected.items()))
        lines += [f"Hand-selected (`{VPA_HAND}`, best candidate by the true final distance; "
                  f"every candidate is in the log): {chosen}.", ""]
    return lines


def _label_order(domain: str, labels: list[str]) -> list[str]:
    paper_labels = [r.label for r in paper.TABLES.get(domain, ())]

    def key(label: str) -> tuple[int, int, str]:
        if label in paper_labels:
            return (0, paper_labels.index(label), label)
        base = label.partition(":")[0].partition("+")[0]
        rank = _ORDER.index(label) if label in _ORDER else (
            len(_ORDER) if base == VPA else len(_ORDER) + 1 if base == INVERSE_ONLY
            else len(_ORDER) + 2)
        return (1, rank, label)

    return sorted(labels, key=key)


def tables_of(outcomes: list[Outcome]) -> list[SuiteTable]:
    """The tables of a list of outcomes, one per suite."""
    by_suite: dict[str, list[Outcome]] = defaultdict(list)
    for o in outcomes:
        by_suite[o.suite].append(o)
    tables = []
    for suite in sorted(by_suite):
        group = by_suite[suite]
        domain = group[0].domain
        rows = rows_of(group)
        hand: dict[str, dict[str, Any]] = {}
        for label, chosen in rows.items():
            if not label.endswith(":hand"):
                continue
            for o in chosen:
                if o.candidate >= 0:
                    n = sum(1 for x in group if x.label == label and x.task_id == o.task_id)
                    hand[o.task_id if label == VPA_HAND else f"{o.task_id} ({label})"] = {
                        "candidate": o.candidate, "episode_id": o.episode_id, "candidates": n}
        tables.append(SuiteTable(
            suite=suite, domain=domain, tasks=sorted({o.task_id for o in group}),
            rows=[summarize(label, rows[label]) for label in _label_order(domain, list(rows))],
            hand_selected=hand, outcomes=group))
    return tables


def executions_folder(run: str | Path) -> Path:
    """The executions folder of a run folder (or the folder itself when it holds episodes).

    Raises:
        DatasetError: neither exists, or the folder holds no execution episode.
    """
    p = Path(run)
    if (p / EXECUTIONS_DIR).is_dir():
        folder = p / EXECUTIONS_DIR
    elif p.is_dir():
        folder = p
    else:
        raise DatasetError(f"{p}: no such run folder; give the --out folder of `vpa eval`")
    if not list_episodes(folder):
        partials = len(list_partials(folder))
        also = f" (only {partials} .partial file(s) of a killed run)" if partials else ""
        raise DatasetError(f"{folder}: no execution episodes (*.mcap){also}; a report needs "
                           "the --out folder of a `vpa eval` that ran (or its executions/)")
    return folder


def check_out_folder(out: str | Path, ours: tuple[str, ...] = ()) -> None:
    """Refuse an evaluation ``--out`` that is a file or a folder holding foreign files.

    Args:
        out: the run folder (new, empty, or an evaluation's to resume).
        ours: names besides ``executions/`` and the report files that a run folder holds.

    Raises:
        DatasetError: ``out`` is not a folder, or holds anything else.
    """
    p = Path(out)
    if not p.exists() and not p.is_symlink():
        return
    if not p.is_dir():
        raise DatasetError(f"--out {p}: exists and is not a folder; give a new or empty folder "
                           "(or an earlier evaluation's, to resume it)")
    allowed = {EXECUTIONS_DIR, REPORT_JSON, REPORT_MD, REPORT_PNG, *ours}
    foreign = sorted(q.name for q in p.iterdir()
                     if q.name not in allowed and not q.name.startswith("."))
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" (+{len(foreign) - 5} more)" if len(foreign) > 5
                                          else "")
        raise DatasetError(f"--out {p}: holds files that are not an evaluation's ({shown}); "
                           "give a new or empty folder, nothing there is touched")


def build_report(run: str | Path, *, executions: Executions | None = None,
                 progress: bool = False) -> Report:
    """Read every execution episode of a run and compute its tables.

    Args:
        run: the run folder (``runs/NAME``, holding ``executions/``) or an executions folder.
        executions: outcomes already read (the evaluation passes its own).
        progress: a progress bar while reading.

    Raises:
        DatasetError: no such folder.
    """
    folder = executions_folder(run)
    run_dir = folder.parent if folder.name == EXECUTIONS_DIR else folder
    if executions is None:
        if progress:
            import sys

            from tqdm import tqdm

            from vpa.log.dataset import list_episodes

            with tqdm(total=len(list_episodes(folder)), desc="report", unit="episode",
                      file=sys.stderr, leave=False) as bar:
                executions = read_outcomes(folder, progress=bar.update)
        else:
            executions = read_outcomes(folder)
    return Report(run_dir, executions, tables_of(executions.outcomes))
