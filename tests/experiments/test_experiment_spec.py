"""Experiment files: every shipped one loads; bad keys and values are one line naming the file
and the key; presets and overrides land where they say."""

from __future__ import annotations

from pathlib import Path

import pytest

from vpa.errors import SpecError
from vpa.experiments.spec import (
    SCHEDULE_FIELDS,
    eval_config,
    find_experiment,
    load_experiment,
    repo_root,
    train_config,
)

SHIPPED = sorted(p.stem for p in (repo_root() / "experiments").glob("*.toml"))

DEMO = (repo_root() / "experiments" / "demo.toml").read_text()


def write(tmp_path: Path, text: str, name: str = "exp") -> Path:
    p = tmp_path / "experiments" / f"{name}.toml"
    p.parent.mkdir(parents=True, exist_ok=True)
    # the recorder specs of the shipped file, by absolute path
    p.write_text(text.replace('"recorders/', f'"{repo_root()}/recorders/'))
    return p


def test_every_results_table_has_a_file() -> None:
    assert SHIPPED == ["block-wall", "demo", "rope-moving", "rope-static", "two-block"]


@pytest.mark.parametrize("name", SHIPPED)
@pytest.mark.parametrize("preset", ["", "debug"])
def test_shipped_experiments_load(name: str, preset: str) -> None:
    exp = load_experiment(name, preset=preset)
    assert exp.name == name and exp.file_name == f"experiments/{name}.toml"
    assert exp.config.title and exp.config.methods
    for dataset in exp.config.datasets().values():
        for rec in dataset.record:
            assert exp.spec_path(rec.spec).is_file()
            assert rec.episodes >= 1
    for job in exp.config.jobs():
        for needed in job.needs:  # trained before the jobs that name them
            assert [j.name for j in exp.config.jobs()].index(needed) < \
                [j.name for j in exp.config.jobs()].index(job.name)
        if preset == "debug":
            assert job.values["preset"] == "debug"
            assert not set(job.values) & set(SCHEDULE_FIELDS)
    if preset == "debug":
        assert exp.config.eval["tasks"] == exp.config.debug.tasks
        assert all(r.episodes <= exp.config.debug.episodes
                   for d in exp.config.datasets().values() for r in d.record)


def test_best_configuration_first_and_the_papers_method_a_row() -> None:
    for name in SHIPPED:
        methods = load_experiment(name).config.methods
        assert methods[0] == "vpa+graph+final" and "vpa" in methods


def test_the_paper_rows_of_table_one_include_batch_rl() -> None:
    exp = load_experiment("two-block")
    assert "batch-rl" in exp.config.methods and exp.config.eval["dataset"] == "rl"
    assert exp.config.datasets()["rl"].record[0].episodes == 1500
    tracker = next(j for j in exp.config.jobs() if j.name == "tracker")
    assert tracker.values["cigan_images"] == "both" and tracker.values["symmetries"] == "d4"


def test_rope_settings_of_the_best_rows() -> None:
    for name, share in (("rope-static", 0.05), ("rope-moving", 0.12)):
        exp = load_experiment(name)
        assert exp.config.models["cigan"]["net"] == {"recon_fg_share": share}
        assert exp.config.eval["act"]["plan"]["graph"]["redraw_retries"] == 20
        cfg = eval_config(exp.config.eval, paths={n: f"m/{n}" for n in exp.config.models},
                          datasets={}, out="o")
        assert cfg.act.plan.graph.redraw_retries == 20


def test_find_by_name_or_path(tmp_path: Path) -> None:
    assert find_experiment("demo") == repo_root() / "experiments" / "demo.toml"
    p = write(tmp_path, DEMO)
    assert find_experiment(p) == p
    with pytest.raises(SpecError, match=r"nope: no such experiment file; give a path or one "
                                        r"of block-wall, demo, rope-moving"):
        find_experiment("nope")


@pytest.mark.parametrize(("text", "message"), [
    ("bogus = 1\n" + DEMO,
     r"exp\.toml: unknown key\(s\) 'bogus'; valid keys here: description, title, threads"),
    (DEMO.replace("epochs = 8", "epoch = 8"),
     r"exp\.toml: models\.cigan: unknown key\(s\) 'epoch'; valid keys here: model, preset, "
     r"epochs.*, data$"),
    (DEMO.replace("epochs = 8", "epochs = 0"), r"exp\.toml: models\.cigan: epochs must be >= 1"),
    (DEMO.replace('cigan_model = "cigan"', 'cigan_model = "gan"'),
     r"models\.tracker: cigan_model 'gan' is not a job of the experiment; jobs: cigan, inverse"),
    (DEMO.replace('inverse = "tracker"', 'inverse = "trakcer"'),
     r"exp\.toml: eval: inverse 'trakcer' is not a job of the experiment"),
    (DEMO.replace('"vpa+graph",', '"vpa+grpah",'), r"exp\.toml: eval: unknown method"),
    (DEMO.replace('suite = "block-wall"', 'suite = "block-wal"'), r"exp\.toml: eval: .*block-wal"),
    (DEMO.replace("episodes = 100", "episodes = -1"),
     r"exp\.toml: data\.main: record\[0\]: episodes must be >= 0, got -1|"
     r"exp\.toml: data\.main.*episodes must be >= 0"),
    (DEMO.replace("reconstruct_observation = true", "reconstruct_observation = 3"),
     r"exp\.toml: eval: act: reconstruct_observation 3 is not one of auto, on, off"),
    (DEMO.replace('model = "cigan"', 'model = "cigan"\ndataset = "x"'),
     r"models\.cigan: dataset are set by vpa run"),
    (DEMO.replace("[debug]", "[debug]\nsteps = 3"),
     r"exp\.toml: debug: unknown key\(s\) 'steps'; valid keys here: episodes, tasks"),
    ("title = [", r"exp\.toml: not valid TOML"),
])
def test_bad_files_are_one_line_naming_the_key(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(SpecError, match=message) as info:
        load_experiment(write(tmp_path, text))
    assert "\n" not in str(info.value)


def test_a_missing_recorder_spec_is_named(tmp_path: Path) -> None:
    p = tmp_path / "e.toml"
    p.write_text(DEMO.replace("recorders/block-wall-human.toml", "recorders/nope.toml"))
    with pytest.raises(SpecError, match=r"e\.toml: data\.main\.record\[1\]: .*nope\.toml"):
        load_experiment(p)


def test_jobs_that_name_each_other_in_a_circle(tmp_path: Path) -> None:
    text = DEMO.replace('[models.cigan]\nmodel = "cigan"',
                        '[models.cigan]\nmodel = "classifier"\ncigan_model = "tracker"')
    with pytest.raises(SpecError, match=r"names itself through"):
        load_experiment(write(tmp_path, text)).config.jobs()


def test_overrides_are_dotted_toml_literals() -> None:
    exp = load_experiment("demo", sets=["eval.tasks=5", "models.cigan.net.z_dim=0",
                                        "eval.act.plan.graph.redraw_retries=20",
                                        'data.main.record=[{spec="recorders/block-wall-human'
                                        '.toml", episodes=3}]'])
    assert exp.config.eval["tasks"] == 5
    assert exp.sets[0] == "eval.tasks=5"
    cigan = next(j for j in exp.config.jobs() if j.name == "cigan")
    cfg = train_config(cigan, preset="small", paths={}, dataset="d", out="o")
    assert cfg.net.to_dict() == {"z_dim": 0}
    assert cfg.epochs == 8 and cfg.batch_size == 32 and cfg.max_steps_per_epoch == 150
    assert [r.episodes for r in exp.config.datasets()["main"].record] == [3]
    with pytest.raises(SpecError, match=r"--set models\.cigann\.epochs=3: models\.cigann is not "
                                        r"in the experiment; jobs: cigan, inverse"):
        load_experiment("demo", sets=["models.cigann.epochs=3"])
    with pytest.raises(SpecError, match=r"expected KEY=VALUE"):
        load_experiment("demo", sets=["eval.tasks"])
    with pytest.raises(SpecError, match=r"eval: tasks must be >= 0"):
        load_experiment("demo", sets=["eval.tasks=-3"])
    with pytest.raises(SpecError, match=r"--preset 'huge' is not one of debug, small, paper"):
        load_experiment("demo", preset="huge")


def test_debug_preset_shrinks_everything() -> None:
    full = load_experiment("two-block")
    debug = load_experiment("two-block", preset="debug")
    assert full.config.eval["tasks"] == 50 and debug.config.eval["tasks"] == 2
    assert debug.config.eval["act"]["max_steps"] == 20  # the file's [debug] set
    assert debug.config.eval["rl_preset"] == "debug"
    assert [r.episodes for r in debug.config.datasets()["rl"].record] == [4]
    cigan = next(j for j in debug.config.jobs() if j.name == "cigan")
    cfg = train_config(cigan, preset="debug", paths={}, dataset="d", out="o")
    assert (cfg.epochs, cfg.batch_size, cfg.max_steps_per_epoch) == (2, 8, 3)
    assert debug.settings() != full.settings()
