"""Experiment files: one TOML file per results table (``experiments/*.toml``).

An experiment names its data (recorder specs and counts), every model job (a training config
without its dataset and run folder) and the evaluation (an ``EvalConfig`` table)::

    description = "block-wall, the paper's Table II"

    [data.main]                         # datasets by name (models pick one; default: main)
    record = [{spec = "recorders/block-wall-random-poke.toml", episodes = 100},
              {spec = "recorders/block-wall-human.toml", episodes = 1400}]

    [models.cigan]                      # model jobs by name: TrainConfig fields
    model = "cigan"
    epochs = 80
    [models.tracker]
    model = "inverse"
    cigan_model = "cigan"               # another job of this file, by name
    cigan_images = "both"
    symmetries = "d4"

    [eval]                              # EvalConfig fields; model fields name jobs
    suite = "block-wall"
    methods = ["vpa+graph+final", "vpa", "inverse-only"]
    cigan = "cigan"
    inverse = "tracker"
    [eval.act.plan.graph]
    redraw_retries = 20

    [debug]                             # what --preset debug shrinks besides the models
    episodes = 4
    tasks = 2
    set = ["eval.act.max_steps=20"]

Overrides are the dotted ``a.b.c=VALUE`` of :mod:`vpa.config` (``eval.tasks=5``,
``models.cigan.net.z_dim=0``, ``data.main.record=[...]``). Every problem is one
:class:`~vpa.errors.SpecError` line naming the file, the key and the allowed values.

``--preset NAME`` trains every job on that preset's schedule (the jobs' ``epochs``,
``batch_size``, ``max_steps_per_epoch`` and ``checkpoint_every`` are dropped); ``debug`` also
applies the ``[debug]`` table, so that the whole experiment runs in seconds.
"""

from __future__ import annotations

import copy
import hashlib
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vpa.config import Config, bounded, check_keys, parse_set
from vpa.errors import SpecError

EXPERIMENTS_DIR = "experiments"
DEBUG = "debug"
DEFAULT_DATA = "main"

SCHEDULE_FIELDS = ("epochs", "batch_size", "max_steps_per_epoch", "checkpoint_every")
"""Training fields a ``--preset`` replaces by the preset's own schedule."""

JOB_FIELDS_SET_BY_RUNNER = ("dataset", "out", "threads")
"""TrainConfig fields an experiment does not set: the runner fills them in."""

MODEL_REFERENCES = ("cigan_model",)
"""TrainConfig fields that name another job of the experiment (its run folder is passed)."""

EVAL_MODEL_REFERENCES = ("cigan", "inverse", "classifier", "goal_inverse", "vae")
"""EvalConfig fields that name a job of the experiment."""

EVAL_SET_BY_RUNNER = ("out", "threads")
"""EvalConfig fields an experiment does not set: the runner fills them in."""


@dataclass(frozen=True)
class RecordConfig(Config):
    """One recorder spec and how many of its episodes the dataset holds.

    Attributes:
        spec: the recorder spec file (``recorders/*.toml``); a relative path is looked up
            beside the experiment file's folder (``experiments/``), then in the working
            directory.
        episodes: episodes of this spec and seed in the dataset (0: the spec's own count).
        seed: the spec seed (-1: the spec's own).
    """

    spec: str = ""
    episodes: int = bounded(0, ge=0)
    seed: int = bounded(-1, ge=-1)

    def problems(self) -> list[str]:
        """The spec must be named."""
        return [] if self.spec else ["spec must name a recorder spec file (recorders/*.toml)"]


@dataclass(frozen=True)
class DatasetConfig(Config):
    """One dataset folder of the experiment (``OUT/data/NAME``).

    Attributes:
        record: the recorder specs recorded into it, with their counts.
    """

    record: tuple[RecordConfig, ...] = ()

    def problems(self) -> list[str]:
        """At least one recorder spec."""
        return [] if self.record else ["record must list at least one recorder spec, e.g. "
                                       "record = [{spec = \"recorders/two-block-human.toml\"}]"]


@dataclass(frozen=True)
class DebugConfig(Config):
    """What ``--preset debug`` does besides training every job on the debug preset.

    Attributes:
        episodes: episodes recorded per recorder spec (at most).
        tasks: suite tasks evaluated.
        hand_candidates: candidate plans executed per task by the ``:hand`` methods.
        set: more ``KEY=VALUE`` overrides of the experiment under debug (e.g. a smaller step
            budget, ``eval.act.max_steps=20``).
    """

    episodes: int = bounded(4, ge=1)
    tasks: int = bounded(2, ge=1)
    hand_candidates: int = bounded(2, ge=1)
    set: tuple[str, ...] = ()


@dataclass(frozen=True)
class ExperimentConfig(Config):
    """One experiment: data, model jobs, evaluation.

    Attributes:
        description: what the experiment measures (one line).
        title: the heading of its table in ``docs/results.md``.
        threads: torch CPU threads of every stage (0: torch's default).
        workers: worker processes of the recording and evaluation stages (evaluation: one
            suite task per process at a time).
        replay_tasks: the executions of this many tasks go into ``OUT/executions.rrd``
            (0: none).
        data: datasets by name, each a :class:`DatasetConfig` table.
        models: model jobs by name, each a table of TrainConfig fields (without
            ``dataset``, ``out`` and ``threads``) and ``data``, the dataset it trains on.
        eval: the EvalConfig table (without ``out`` and ``threads``); its model fields
            name jobs, its ``dataset`` a dataset.
        debug: the ``--preset debug`` sizes.
    """

    description: str = ""
    title: str = ""
    threads: int = bounded(0, ge=0)
    workers: int = bounded(2, ge=1)
    replay_tasks: int = bounded(0, ge=0)
    data: dict[str, Any] = field(default_factory=dict)
    models: dict[str, Any] = field(default_factory=dict)
    eval: dict[str, Any] = field(default_factory=dict)
    debug: DebugConfig = field(default_factory=DebugConfig)

    def problems(self) -> list[str]:
        """Every dataset, job and the evaluation, checked (the first problem of each)."""
        found: list[str] = []
        for kind, table in (("data", self.data), ("models", self.models),
                            ("eval", self.eval)):
            if not isinstance(table, Mapping):
                found.append(f"{kind} must be a table, got {table!r}")
        if found:
            return found
        if not self.data:
            found.append("data: no dataset; add a [data.main] table with record = [...]")
        for name, table in self.data.items():
            try:
                DatasetConfig.from_dict(table, f"data.{name}")
            except SpecError as exc:
                found.append(str(exc))
        if not self.models:
            found.append("models: no model job; add a [models.NAME] table")
        for name, table in self.models.items():
            found += _job_problems(name, table, self.data, self.models)
        found += _eval_problems(self.eval, self.data, self.models)
        return found

    # -- typed views ----------------------------------------------------------------------

    def datasets(self) -> dict[str, DatasetConfig]:
        """The datasets, by name."""
        return {name: DatasetConfig.from_dict(t, f"data.{name}") for name, t in self.data.items()}

    def jobs(self) -> list[ModelJob]:
        """The model jobs in training order (a job after the jobs it names)."""
        order: list[str] = []

        def visit(name: str, trail: tuple[str, ...]) -> None:
            if name in order:
                return
            if name in trail:
                raise SpecError(f"models.{name}: names itself through "
                                f"{' -> '.join((*trail, name))}")
            for ref in MODEL_REFERENCES:
                other = self.models[name].get(ref, "")
                if other:
                    visit(other, (*trail, name))
            order.append(name)

        for name in self.models:
            visit(name, ())
        return [ModelJob.of(name, self.models[name]) for name in order]

    @property
    def methods(self) -> list[str]:
        """The evaluated methods, in the file's order."""
        return list(self.eval.get("methods", []))


@dataclass(frozen=True)
class ModelJob:
    """One training job of an experiment.

    Attributes:
        name: its name in the file (its run folder is ``OUT/models/NAME``).
        data: the dataset it trains on.
        values: its TrainConfig fields (model references by job name).
    """

    name: str
    data: str
    values: dict[str, Any]

    @classmethod
    def of(cls, name: str, table: Mapping[str, Any]) -> ModelJob:
        """The job of a ``[models.NAME]`` table."""
        values = dict(table)
        data = str(values.pop("data", DEFAULT_DATA))
        return cls(name=name, data=data, values=values)

    @property
    def needs(self) -> list[str]:
        """The jobs it names."""
        return [self.values[r] for r in MODEL_REFERENCES if self.values.get(r)]


@dataclass(frozen=True)
class Experiment:
    """An experiment file, resolved: preset and overrides applied, validated.

    Attributes:
        name: the file stem.
        path: the file.
        text_sha256: sha256 of the file's text.
        preset: ``--preset`` ("" for the file's own presets).
        sets: the ``--set`` overrides applied.
        config: the resolved experiment.
        spec_sha256: sha256 of each recorder spec's text, by spec path as written.
    """

    name: str
    path: Path
    text_sha256: str
    preset: str
    sets: tuple[str, ...]
    config: ExperimentConfig
    spec_sha256: dict[str, str]

    def settings(self) -> dict[str, Any]:
        """What a run folder must have been made with (compared on resume)."""
        return {"experiment": self.name, "preset": self.preset,
                "config": self.config.to_dict(), "recorder_specs": self.spec_sha256}

    @property
    def file_name(self) -> str:
        """The file, relative to the repository when it is a shipped experiment."""
        try:
            return str(self.path.resolve().relative_to(repo_root()))
        except ValueError:
            return str(self.path)

    def spec_path(self, spec: str) -> Path:
        """A recorder spec path of the file, resolved (see :class:`RecordConfig`)."""
        return resolve_spec_path(spec, self.path)


# -- the configs of the stages -----------------------------------------------------------------


def train_keys() -> list[str]:
    """The keys of a ``[models.NAME]`` table: the TrainConfig fields less those the runner
    sets, and ``data``."""
    import dataclasses

    from vpa.train.config import TrainConfig

    return [f.name for f in dataclasses.fields(TrainConfig)
            if f.name not in JOB_FIELDS_SET_BY_RUNNER] + ["data"]


def train_config(job: ModelJob, *, preset: str, paths: Mapping[str, str], dataset: str,
                 out: str, threads: int = 0) -> Any:
    """The ``TrainConfig`` of one job (model references replaced by run folders).

    Raises:
        SpecError: an unknown key or a bad value.
    """
    from vpa.train import resolve

    values = {k: v for k, v in job.values.items() if k not in ("model", "preset")}
    for ref in MODEL_REFERENCES:
        if values.get(ref):
            values[ref] = paths[values[ref]]
    return resolve(str(job.values["model"]), dataset, out, preset, threads=threads or None,
                   **values)


def eval_config(table: Mapping[str, Any], *, paths: Mapping[str, str],
                datasets: Mapping[str, str], out: str, threads: int = 0) -> Any:
    """The ``EvalConfig`` of the experiment's ``[eval]`` table (jobs replaced by run folders,
    the dataset by its folder).

    Raises:
        SpecError: an unknown key or a bad value.
    """
    from vpa.evaluate.run import EvalConfig

    values = dict(table)
    for ref in EVAL_MODEL_REFERENCES:
        if values.get(ref):
            values[ref] = paths[values[ref]]
    if values.get("dataset"):
        values["dataset"] = datasets[values["dataset"]]
    return EvalConfig.from_dict({**values, "out": out, "threads": threads})


def check_eval(cfg: Any) -> None:
    """Every method's act settings, checked before anything runs.

    Raises:
        SpecError: a bad suite, method or act setting.
    """
    from vpa.evaluate.run import act_config_for
    from vpa.evaluate.suites import load_suite

    domain = load_suite(cfg.suite).domain
    for m in cfg.parsed_methods:
        if not m.is_batch_rl:
            act_config_for(domain, cfg, m, 0 if m.select == "hand" else -1)


_CONFIG_HEAD = re.compile(r"^[a-z][a-z ]* config: ")


def _strip_config_name(message: str) -> str:
    """``train config: unknown key ...`` → ``unknown key ...`` (the caller names the path)."""
    return _CONFIG_HEAD.sub("", message, count=1)


def _job_problems(name: str, table: Any, data: Mapping[str, Any],
                  models: Mapping[str, Any]) -> list[str]:
    where = f"models.{name}"
    if not isinstance(table, Mapping):
        return [f"{where} must be a table of training settings, got {table!r}"]
    set_here = sorted(set(table) & set(JOB_FIELDS_SET_BY_RUNNER))
    if set_here:
        return [f"{where}: {', '.join(set_here)} are set by vpa run (the dataset by "
                f"data = \"NAME\", the run folder OUT/models/{name}, threads by the "
                "experiment's threads)"]
    allowed = train_keys()
    unknown = [k for k in table if k not in allowed]
    if unknown:
        return [f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; valid keys here: "
                f"{', '.join(allowed)}"]
    if "model" not in table:
        return [f"{where}: model must be set (cigan, inverse, classifier, vae)"]
    job = ModelJob.of(name, table)
    found = []
    if job.data not in data:
        found.append(f"{where}: data {job.data!r} is not a dataset of the experiment; "
                     f"datasets: {', '.join(data) or '(none)'}")
    for ref in MODEL_REFERENCES:
        other = job.values.get(ref, "")
        if other and other not in models:
            found.append(f"{where}: {ref} {other!r} is not a job of the experiment; jobs: "
                         f"{', '.join(models)}")
    if found:
        return found
    try:
        train_config(job, preset=str(job.values.get("preset", "small")),
                     paths={n: f"models/{n}" for n in models}, dataset="data", out="out")
    except SpecError as exc:
        return [f"{where}: {_strip_config_name(str(exc))}"]
    return []


def _eval_problems(table: Mapping[str, Any], data: Mapping[str, Any],
                   models: Mapping[str, Any]) -> list[str]:
    if not table:
        return ["eval: no evaluation; add an [eval] table (suite, methods, models)"]
    set_here = sorted(set(table) & set(EVAL_SET_BY_RUNNER))
    if set_here:
        return [f"eval: {', '.join(set_here)} are set by vpa run (the folder OUT/eval, "
                "threads by the experiment's threads)"]
    found = []
    for ref in EVAL_MODEL_REFERENCES:
        other = table.get(ref, "")
        if other and other not in models:
            found.append(f"eval: {ref} {other!r} is not a job of the experiment; jobs: "
                         f"{', '.join(models)}")
    if table.get("dataset") and table["dataset"] not in data:
        found.append(f"eval: dataset {table['dataset']!r} is not a dataset of the "
                     f"experiment; datasets: {', '.join(data)}")
    if found:
        return found
    try:
        check_eval(eval_config(table, paths={n: f"models/{n}" for n in models},
                               datasets={n: f"data/{n}" for n in data}, out="eval"))
    except SpecError as exc:
        return [f"eval: {_strip_config_name(str(exc))}"]
    return []


# -- files -----------------------------------------------------------------------------------


def repo_root() -> Path:
    """The folder that holds the shipped ``experiments/`` and ``recorders/``."""
    return Path(__file__).resolve().parents[2]


def find_experiment(name_or_path: str | Path) -> Path:
    """An experiment file by path, or by name in ``experiments/`` (the working directory's,
    then the repository's).

    Raises:
        SpecError: no such file (naming the experiments there are).
    """
    p = Path(name_or_path)
    if p.is_file():
        return p
    stem = p.name.removesuffix(".toml")
    for folder in (Path.cwd() / EXPERIMENTS_DIR, repo_root() / EXPERIMENTS_DIR):
        candidate = folder / f"{stem}.toml"
        if p.parent == Path(".") and candidate.is_file():
            return candidate
    known = sorted(q.stem for q in (repo_root() / EXPERIMENTS_DIR).glob("*.toml"))
    raise SpecError(f"{name_or_path}: no such experiment file; give a path or one of "
                    f"{', '.join(known) or '(none shipped)'}")


def resolve_spec_path(spec: str, experiment: Path) -> Path:
    """A recorder spec path: absolute, or relative to the folder above the experiment file's
    (the repository of ``experiments/NAME.toml``), else to the working directory."""
    p = Path(spec)
    if p.is_absolute():
        return p
    beside = experiment.resolve().parent.parent / p
    return beside if beside.is_file() or not p.is_file() else p


def _sha256(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def apply_set(tree: dict[str, Any], item: str) -> None:
    """Apply one ``a.b.c=VALUE`` to a raw experiment tree, checking the keys that the
    experiment itself defines (deeper keys are checked when the tree is validated).

    Raises:
        SpecError: not KEY=VALUE, an unknown top-level key, or an unknown dataset or job.
    """
    path, value = parse_set(item)
    check_keys(ExperimentConfig, {path[0]: None})
    if path[0] in ("data", "models") and len(path) > 1 and path[1] not in tree.get(path[0], {}):
        raise SpecError(f"--set {item}: {path[0]}.{path[1]} is not in the experiment; "
                        f"{'datasets' if path[0] == 'data' else 'jobs'}: "
                        f"{', '.join(tree.get(path[0], {}))}")
    if path[0] == "debug" and len(path) > 1:
        check_keys(DebugConfig, {path[1]: None}, "debug")
    node = tree
    for i, part in enumerate(path[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise SpecError(f"--set {item}: {'.'.join(path[:i + 1])} is a value, not a "
                            "group of settings")
        node = child
    node[path[-1]] = value


def _with_preset(tree: dict[str, Any], preset: str, spec_counts: Mapping[str, int]) -> None:
    """Apply ``--preset`` to a raw tree in place (see the module docstring)."""
    for table in tree.get("models", {}).values():
        if isinstance(table, dict):
            for k in SCHEDULE_FIELDS:
                table.pop(k, None)
            table["preset"] = preset
    if preset != DEBUG:
        return
    debug = DebugConfig.from_dict(tree.get("debug", {}), "debug")
    for dataset in tree.get("data", {}).values():
        for rec in dataset.get("record", []) if isinstance(dataset, dict) else []:
            if isinstance(rec, dict):
                own = rec.get("episodes") or spec_counts.get(str(rec.get("spec")), debug.episodes)
                rec["episodes"] = min(int(own), debug.episodes)
    ev = tree.setdefault("eval", {})
    ev["tasks"] = min(int(ev.get("tasks") or debug.tasks), debug.tasks)
    ev["hand_candidates"] = min(int(ev.get("hand_candidates") or debug.hand_candidates),
                                debug.hand_candidates)
    ev["rl_preset"] = DEBUG
    for item in debug.set:
        apply_set(tree, item)


def _spec_facts(tree: Mapping[str, Any], path: Path) -> tuple[dict[str, str], dict[str, int]]:
    """sha256 and episode count of every recorder spec the tree names."""
    from vpa.record.spec import load_spec

    shas: dict[str, str] = {}
    counts: dict[str, int] = {}
    for name, dataset in tree.get("data", {}).items():
        records = dataset.get("record", []) if isinstance(dataset, Mapping) else []
        for i, rec in enumerate(records if isinstance(records, list) else []):
            spec = rec.get("spec") if isinstance(rec, Mapping) else None
            if not isinstance(spec, str) or not spec or spec in shas:
                continue
            file = resolve_spec_path(spec, path)
            try:
                loaded = load_spec(file)
            except SpecError as exc:
                raise SpecError(f"data.{name}.record[{i}]: {exc}") from None
            shas[spec] = loaded.sha256
            counts[spec] = loaded.episodes
    return shas, counts


def load_experiment(name_or_path: str | Path, *, preset: str = "",
                    sets: Sequence[str] = ()) -> Experiment:
    """Read, resolve and validate an experiment file.

    Args:
        name_or_path: a path, or a name in ``experiments/``.
        preset: ``--preset`` ("" for the jobs' own); ``debug`` applies ``[debug]`` too.
        sets: ``--set`` overrides, applied after the preset.

    Raises:
        SpecError: one line naming the file, the key and what is allowed.
    """
    path = find_experiment(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: cannot read the experiment ({exc})") from exc
    try:
        tree = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from exc
    try:
        config, shas = resolve_tree(tree, path, preset, sets)
    except SpecError as exc:
        raise SpecError(f"{path}: {_strip_config_name(str(exc))}") from None
    return Experiment(name=path.stem, path=path, text_sha256=_sha256(text), preset=preset,
                      sets=tuple(sets), config=config, spec_sha256=shas)


def resolve_tree(tree: Mapping[str, Any], path: Path, preset: str = "",
                 sets: Iterable[str] = ()) -> tuple[ExperimentConfig, dict[str, str]]:
    """The validated config of a raw experiment tree, with the preset and overrides.

    Returns:
        The config and the sha256 of each recorder spec it names.

    Raises:
        SpecError: an unknown key, a bad value, a missing spec file.
    """
    from vpa.train.config import SCHEDULES

    raw = copy.deepcopy(dict(tree))
    check_keys(ExperimentConfig, raw)
    if preset and preset not in SCHEDULES:
        raise SpecError(f"--preset {preset!r} is not one of {', '.join(SCHEDULES)}")
    shas, counts = _spec_facts(raw, path)
    if preset:
        _with_preset(raw, preset, counts)
    for item in sets:
        apply_set(raw, item)
    shas, _ = _spec_facts(raw, path)  # an override may name other specs
    return ExperimentConfig.from_dict(raw), shas
