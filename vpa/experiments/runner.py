"""``run_experiment``: every stage of an experiment, each reused when it is done.

    exp = load_experiment("demo", preset="debug")
    result = run_experiment(exp, "runs/demo-debug")
    print(result.markdown)

Layout of a run folder::

    OUT/experiment.json        the resolved experiment (a rerun must match it)
    OUT/data/NAME/             each dataset's episodes and index (vpa record, vpa build)
    OUT/models/NAME/           each model job's run (vpa train)
    OUT/eval/                  the evaluation (vpa eval): executions/, report.{json,md,png}
    OUT/run.json               what ran: stages, timings, models, commit and machine
    OUT/executions.rrd         a few executions beside their plans (``replay_tasks``)

Stages: record → build → train each model → eval → report. Each is a projection of what the
one before wrote: recorded episodes are counted by spec seed, a finished training run is not
retrained (an unfinished one resumes), executions already logged are skipped. A folder made
with other settings is refused in one line naming the first key that differs.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vpa.config import first_difference
from vpa.errors import RunMismatchError, SpecError
from vpa.experiments.spec import Experiment, eval_config, train_config

EXPERIMENT_JSON = "experiment.json"
RUN_JSON = "run.json"
RUN_FORMAT = "vpa-run-1"
DATA_DIR = "data"
MODELS_DIR = "models"
EVAL_DIR = "eval"
REPLAY_RRD = "executions.rrd"

RESUMABLE = ("config.threads", "config.workers", "config.replay_tasks", "config.description",
             "config.title", "config.eval.methods", "config.eval.tasks", "config.eval.report",
             "config.eval.figure", "config.debug")
"""Settings a rerun may change: they decide how much is run or shown, not what a stage
computes (``vpa eval`` resumes with other methods and tasks)."""

Say = Callable[[str], None]


def _say(msg: str) -> None:
    print(f"[run] {msg}", file=sys.stderr, flush=True)


# -- machine and provenance -------------------------------------------------------------------


@dataclass
class Stage:
    """One stage as it ran.

    Attributes:
        name: ``record``, ``build``, ``train NAME``, ``eval``, ``report``.
        seconds: its wall time.
        reused: nothing had to be done.
        detail: one line about what it did.
    """

    name: str
    seconds: float
    reused: bool
    detail: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-able."""
        return {"name": self.name, "seconds": round(self.seconds, 2), "reused": self.reused,
                "detail": self.detail}


@dataclass
class RunResult:
    """What :func:`run_experiment` did.

    Attributes:
        out: the run folder.
        stages: every stage, in order.
        models: run folder of each job.
        report: the evaluation's report files, by kind (``json``, ``markdown``, ``figure``).
        markdown: the report's tables.
        rrd: the replay file ("" when none).
        seconds: wall time.
        datasets: each dataset's folder and episode counts.
        methods: the evaluated methods, in the experiment's order.
    """

    out: Path
    stages: list[Stage] = field(default_factory=list)
    models: dict[str, str] = field(default_factory=dict)
    report: dict[str, str] = field(default_factory=dict)
    markdown: str = ""
    rrd: str = ""
    seconds: float = 0.0
    datasets: dict[str, dict[str, Any]] = field(default_factory=dict)
    methods: list[str] = field(default_factory=list)


def _check_folder(out: Path, exp: Experiment) -> None:
    """Refuse a run folder made with other settings (naming the first key that differs)."""
    saved_path = out / EXPERIMENT_JSON
    if not saved_path.is_file():
        if out.is_dir() and any(out.iterdir()):
            raise SpecError(f"{out} exists and is not an experiment run (no "
                            f"{EXPERIMENT_JSON}); choose another --out")
        return
    try:
        saved = json.loads(saved_path.read_text())
    except (OSError, ValueError) as exc:
        raise SpecError(f"{saved_path} is unreadable ({exc}); choose another --out") from exc
    mine = json.loads(json.dumps(exp.settings()))
    for tree in (saved, mine):
        for key in RESUMABLE:
            _drop(tree, key.split("."))
    where = first_difference(mine, saved)  # in the order of the settings: the preset first
    if where is not None:
        key = where.removeprefix("config.")
        was, now = _short(_get(saved, where)), _short(_get(mine, where))
        # the wording of vpa.config.describe_difference (whose paths cannot hold the dots of
        # the recorder specs' file names)
        raise SpecError(f"{out} was made with other settings ({key}: {was} there, {now} now); "
                        "run with the same settings or choose another --out")


def _short(value: Any, limit: int = 120) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 5] + " ...]"


def _drop(tree: dict[str, Any], path: list[str]) -> None:
    node: Any = tree
    for part in path[:-1]:
        node = node.get(part) if isinstance(node, dict) else None
    if isinstance(node, dict):
        node.pop(path[-1], None)


def _get(tree: Any, dotted: str) -> Any:
    """The value at a dotted path whose keys may hold dots themselves (spec file names)."""
    if not dotted:
        return tree
    if not isinstance(tree, dict):
        return None
    for key in sorted(tree, key=len, reverse=True):
        if dotted == key or dotted.startswith(f"{key}."):
            return _get(tree[key], dotted[len(key) + 1:])
    return None


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)


# -- the stages -------------------------------------------------------------------------------


def _record(exp: Experiment, out: Path, say: Say, progress: bool | None
            ) -> tuple[Stage, dict[str, dict[str, Any]]]:
    from vpa.record.episode import indices_present
    from vpa.record.recorder import record
    from vpa.record.spec import load_spec

    t0 = time.perf_counter()
    made = 0
    summary: dict[str, dict[str, Any]] = {}
    for name, dataset in exp.config.datasets().items():
        folder = out / DATA_DIR / name
        counts: dict[str, int] = {}
        for rec in dataset.record:
            spec = load_spec(exp.spec_path(rec.spec))
            spec = spec.with_overrides(seed=rec.seed if rec.seed >= 0 else None)
            want = rec.episodes or spec.episodes
            have = len(indices_present(folder, spec.domain, spec.stream, spec.seed,
                                       finished_only=True))
            if have > want:
                raise SpecError(f"{folder} holds {have} episodes of {rec.spec} (seed "
                                f"{spec.seed}), the experiment asks for {want}; choose "
                                "another --out")
            if have < want:
                say(f"recording {want - have} {spec.name} episodes into {folder}"
                    + (f" ({have} there)" if have else ""))
                result = record(spec.with_overrides(episodes=want - have), folder,
                                workers=exp.config.workers, progress=progress)
                if result.interrupted:
                    raise KeyboardInterrupt
                made += result.episodes
            counts[rec.spec] = want
        summary[name] = {"folder": str(folder), "episodes": counts}
    detail = f"recorded {made} episodes" if made else "every episode was there"
    return Stage("record", time.perf_counter() - t0, not made, detail), summary


def _build(exp: Experiment, out: Path) -> Stage:
    from vpa.data.build import build_index

    t0 = time.perf_counter()
    read = 0
    for name in exp.config.datasets():
        report = build_index(out / DATA_DIR / name)
        read += report.read
    return Stage("build", time.perf_counter() - t0, not read, f"read {read} episodes")


def _finished_as(run: Path, config: dict[str, Any]) -> bool:
    """Whether ``run`` finished its epochs with this config (threads and device aside)."""
    try:
        done = json.loads((run / "result.json").read_text())
        saved = json.loads((run / "config.json").read_text())
    except (OSError, ValueError):
        return False
    mine = json.loads(json.dumps(config))  # as saved: tuples become lists
    same = all(saved.get(k) == v for k, v in mine.items() if k not in ("threads", "device"))
    return bool(same and done.get("epochs") == mine.get("epochs"))


def _train(exp: Experiment, out: Path, say: Say, progress: bool) -> tuple[list[Stage],
                                                                           dict[str, str]]:
    from vpa.train import train

    paths = {job.name: str(out / MODELS_DIR / job.name) for job in exp.config.jobs()}
    stages = []
    for job in exp.config.jobs():
        t0 = time.perf_counter()
        run = Path(paths[job.name])
        cfg = train_config(job, preset=str(job.values.get("preset", "small")), paths=paths,
                           dataset=str(out / DATA_DIR / job.data), out=str(run),
                           threads=exp.config.threads)
        if _finished_as(run, cfg.to_dict()):
            stages.append(Stage(f"train {job.name}", time.perf_counter() - t0, True,
                                f"reused {run}"))
            say(f"{job.name}: reusing {run}")
            continue
        say(f"training {job.name} ({cfg.model}, {cfg.preset} preset, {cfg.epochs} epochs) "
            f"→ {run}")
        try:
            result = train(cfg, progress=progress)
        except RunMismatchError as exc:
            raise RunMismatchError(f"{run} holds a {job.name} trained with other settings; "
                                   f"delete {run} to train it again ({exc})") from exc
        figures = ", ".join(f"{k}={v:.3g}" for k, v in result.final.items())
        detail = f"{result.steps} steps" + (f"; held-out {figures}" if figures else "")
        say(f"{job.name}: {detail} ({result.seconds:.0f} s)")
        stages.append(Stage(f"train {job.name}", time.perf_counter() - t0, False, detail))
    return stages, paths


def _eval(exp: Experiment, out: Path, paths: Mapping[str, str], say: Say,
          progress: bool | None) -> tuple[Stage, Any]:
    from vpa.evaluate.run import evaluate

    t0 = time.perf_counter()
    datasets = {name: str(out / DATA_DIR / name) for name in exp.config.data}
    cfg = eval_config(exp.config.eval, paths=paths, datasets=datasets, out=str(out / EVAL_DIR),
                      threads=exp.config.threads)
    say(f"evaluating {', '.join(cfg.methods)} on {cfg.tasks or 'every'} {cfg.suite} task(s) "
        f"→ {cfg.out}")
    workers = exp.config.workers
    if workers > 1:  # one process per suite task at a time, each on its share of the cores
        from vpa.parallel import make_backend

        if not cfg.threads:
            cfg = cfg.replace(threads=max(1, (os.cpu_count() or 1) // workers))
        with make_backend(workers=workers) as backend:
            result = evaluate(cfg, progress=progress, backend=backend)
    else:
        result = evaluate(cfg, progress=progress)
    detail = f"ran {result.ran} executions, {result.skipped} already there"
    return Stage("eval", time.perf_counter() - t0, not result.ran, detail), result


def _replay(exp: Experiment, out: Path, suite_tasks: list[str]) -> str:
    from vpa.evaluate.report import executions_folder
    from vpa.log.dataset import list_episodes
    from vpa.replay import ReplayConfig, replay

    wanted = tuple(f"{t}-" for t in suite_tasks[:exp.config.replay_tasks])
    picked = [p for p in list_episodes(executions_folder(out / EVAL_DIR))
              if p.name.startswith(wanted)]
    if not picked:
        return ""
    rrd = out / REPLAY_RRD
    replay(ReplayConfig(paths=tuple(picked), save=rrd, name=f"vpa run {exp.name}"))
    return str(rrd)


def run_experiment(exp: Experiment, out: str | Path, *, say: Say | None = None,
                   progress: bool | None = None, only_data: bool = False) -> RunResult:
    """Run every stage of an experiment into ``out``, reusing what is done.

    Args:
        exp: the experiment (:func:`vpa.experiments.spec.load_experiment`).
        out: the run folder.
        say: where progress lines go (default: stderr).
        progress: progress bars (None: only on a terminal).
        only_data: stop after recording and indexing the datasets.

    Returns:
        What ran, the report's tables and where everything is.

    Raises:
        SpecError: a folder made with other settings, or a bad setting.
        VpaError: any stage failed (its own one-line error).
    """
    import torch

    from vpa.evaluate.report import git_commit, machine_facts

    say = say or _say
    t0 = time.perf_counter()
    folder = Path(out)
    _check_folder(folder, exp)
    folder.mkdir(parents=True, exist_ok=True)
    _write_json(folder / EXPERIMENT_JSON, exp.settings())
    result = RunResult(out=folder, methods=exp.config.methods)
    threads_before = torch.get_num_threads()
    try:
        stage, result.datasets = _record(exp, folder, say, progress)
        result.stages.append(stage)
        result.stages.append(_build(exp, folder))
        if only_data:
            result.seconds = time.perf_counter() - t0
            return result
        stages, result.models = _train(exp, folder, say, progress is not False)
        result.stages += stages
        stage, evaluated = _eval(exp, folder, result.models, say, progress)
        result.stages.append(stage)
    finally:
        torch.set_num_threads(threads_before)
    t_report = time.perf_counter()
    report = evaluated.report
    result.report = {k: str(v) for k, v in evaluated.paths.items()}
    result.markdown = report.markdown()
    tasks = [t for table in report.tables for t in table.tasks]
    result.rrd = _replay(exp, folder, tasks) if exp.config.replay_tasks else ""
    result.stages.append(Stage("report", time.perf_counter() - t_report, False,
                               f"{len(report.outcomes)} executions"))
    result.seconds = time.perf_counter() - t0
    _write_json(folder / RUN_JSON, {
        "format": RUN_FORMAT, "experiment": exp.name, "file": exp.file_name,
        "file_sha256": exp.text_sha256, "preset": exp.preset, "sets": list(exp.sets),
        "title": exp.config.title, "description": exp.config.description,
        "methods": exp.config.methods, "commit": git_commit(), "machine": machine_facts(),
        "stages": [s.to_dict() for s in result.stages],
        "made_by": _made_by(folder, result.stages), "models": result.models,
        "datasets": result.datasets, "report": result.report, "rrd": result.rrd,
        "seconds": round(result.seconds, 1)})
    return result


def _made_by(folder: Path, stages: list[Stage]) -> dict[str, dict[str, Any]]:
    """Per stage, the run that did its work: this one, or (for a reused stage) the one that
    the previous ``run.json`` names, so that a rerun keeps the time the work took."""
    try:
        before = json.loads((folder / RUN_JSON).read_text()).get("made_by", {})
    except (OSError, ValueError, AttributeError):
        before = {}
    out = {}
    for s in stages:
        earlier = before.get(s.name) if isinstance(before, dict) else None
        out[s.name] = earlier if s.reused and isinstance(earlier, dict) else s.to_dict()
    return out
