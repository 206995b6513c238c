"""Every experiment file end to end on the debug preset: every stage runs, a rerun reuses
every stage, a folder of other settings is refused naming the key, and two runs give the same
report."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from support.plan_kit import one_thread

from vpa.errors import SpecError
from vpa.evaluate.methods import parse_methods
from vpa.experiments.runner import EVAL_DIR, RUN_JSON, run_experiment
from vpa.experiments.spec import load_experiment
from vpa.log.dataset import list_episodes

# the default run keeps the demo and two more; the rest carry the slow marker
EXPERIMENTS = [
    "demo", "two-block", "rope-static",
    pytest.param("block-wall", marks=pytest.mark.slow),
    pytest.param("rope-moving", marks=pytest.mark.slow),
]

TIMING = frozenset({"seconds", "seconds_mean", "sha256", "executions_sha256"})
"""Report fields that depend on the clock: wall times, and the hashes of the execution
files (their messages carry wall-clock log times)."""


def _quiet(msg: str) -> None:
    pass


def _without_timing(tree: Any) -> Any:
    if isinstance(tree, dict):
        return {k: _without_timing(v) for k, v in tree.items() if k not in TIMING}
    if isinstance(tree, list):
        return [_without_timing(v) for v in tree]
    return tree


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_experiment_end_to_end_on_debug(tmp_path: Path, name: str) -> None:
    exp = load_experiment(name, preset="debug")
    out = tmp_path / name
    with one_thread():
        result = run_experiment(exp, out, say=_quiet, progress=False)
    assert [s.name for s in result.stages] == (
        ["record", "build"] + [f"train {j.name}" for j in exp.config.jobs()] + ["eval", "report"])
    assert not any(s.reused for s in result.stages[:-1])
    for job in exp.config.jobs():
        assert (out / "models" / job.name / "checkpoints" / "last.pt").is_file()
    report = json.loads(Path(result.report["json"]).read_text())
    (table,) = report["tables"]
    assert table["suite"] == exp.config.eval["suite"]
    assert table["tasks"] == exp.config.debug.tasks
    labels = {r["label"] for r in table["rows"]}
    assert labels == {m.name for m in parse_methods(exp.config.methods)}
    assert report["machine"]["torch"] and report["machine"]["threads"] >= 1
    assert report["commit"] is None or len(report["commit"]["sha"]) == 40
    run = json.loads((out / RUN_JSON).read_text())
    assert run["experiment"] == name and run["file"] == f"experiments/{name}.toml"
    assert run["methods"] == exp.config.methods and run["preset"] == "debug"
    executions = list_episodes(out / EVAL_DIR / "executions")
    mtimes = {p: p.stat().st_mtime_ns for p in executions}
    with one_thread():
        again = run_experiment(exp, out, say=_quiet, progress=False)
    assert all(s.reused for s in again.stages[:-1]), again.stages
    made = json.loads((out / RUN_JSON).read_text())["made_by"]
    assert made["record"] == run["made_by"]["record"] and not made["record"]["reused"]
    assert {p: p.stat().st_mtime_ns for p in executions} == mtimes
    assert again.markdown == result.markdown


def test_demo_twice_gives_the_same_report(tmp_path: Path) -> None:
    exp = load_experiment("demo", preset="debug", sets=["eval.tasks=1", "replay_tasks=0"])
    out = tmp_path / "demo"
    reports = []
    for _ in range(2):
        with one_thread():
            result = run_experiment(exp, out, say=_quiet, progress=False)
        reports.append(json.loads(Path(result.report["json"]).read_text()))
        shutil.rmtree(out)
    assert reports[0]["outcomes"] and reports[0]["tables"][0]["rows"]
    assert _without_timing(reports[0]) == _without_timing(reports[1])


def test_a_folder_of_other_settings_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    sets = ["eval.tasks=1", "eval.methods=[\"inverse-only\"]", "replay_tasks=0"]
    with one_thread():
        run_experiment(load_experiment("demo", preset="debug", sets=sets), out, say=_quiet,
                       progress=False)
    other = load_experiment("demo", preset="debug", sets=[*sets, "models.cigan.lr=0.001"])
    with pytest.raises(SpecError, match=r"demo was made with other settings \(models\.cigan\.lr: "
                                        r"None there, 0\.001 now\); run with the same "
                                        r"settings or choose another --out"):
        run_experiment(other, out, say=_quiet, progress=False)
    full = load_experiment("demo", sets=sets)
    with pytest.raises(SpecError, match=r"other settings \(preset: 'debug' there, '' now\)"):
        run_experiment(full, out, say=_quiet, progress=False)
    # more tasks or another method resume the evaluation (vpa eval's own resumable fields)
    more = load_experiment("demo", preset="debug", sets=[*sets[2:], "eval.tasks=1",
                                                          'eval.methods=["vpa"]'])
    with one_thread():
        result = run_experiment(more, out, say=_quiet, progress=False)
    assert result.stages[-2].name == "eval" and not result.stages[-2].reused
    assert all(s.reused for s in result.stages[:-2])


def test_a_folder_that_is_not_a_run_is_refused(tmp_path: Path) -> None:
    (tmp_path / "x").write_text("mine")
    with pytest.raises(SpecError, match=r"exists and is not an experiment run"):
        run_experiment(load_experiment("demo", preset="debug"), tmp_path, say=_quiet)


def test_vpa_run_command_and_an_edited_recorder_spec(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    from vpa.cli import main

    spec = (tmp_path / "recorders" / "block-wall-random-poke.toml")
    spec.parent.mkdir()
    spec.write_text(Path(load_experiment("demo").spec_path(
        "recorders/block-wall-random-poke.toml")).read_text())
    exp = tmp_path / "experiments" / "mine.toml"
    exp.parent.mkdir()
    demo = load_experiment("demo").path.read_text()
    exp.write_text(demo.replace('"recorders/block-wall-human.toml"',
                                f'"{load_experiment("demo").spec_path("recorders/block-wall-human.toml")}"'))
    out = tmp_path / "out"
    args = ["run", str(exp), "--preset", "debug", "--out", str(out), "--set", "eval.tasks=1",
            "--set", 'eval.methods=["inverse-only"]', "--set", "replay_tasks=0"]
    with one_thread():
        assert main(args) == 0
    text = capsys.readouterr().out
    assert "| `inverse-only` | 1 |" in text and "vpa run mine finished" in text
    # the spec beside the experiment's folder was used; editing it is a change of settings
    spec.write_text(spec.read_text().replace('wall = "fixed"', 'wall = "random"'))
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "(recorder_specs.recorders/block-wall-random-poke.toml: '" in err
    assert len(err.splitlines()) == 1 and err.startswith("vpa run: error: ")
    assert main(["run", "nope"]) == 2
    assert "nope: no such experiment file" in capsys.readouterr().err
