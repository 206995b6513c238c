"""Every suite end to end with debug-preset models: run, log, report, rebuild, resume."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from support.evalkit import TEST_ACT

from vpa.cli import main
from vpa.errors import SpecError
from vpa.evaluate.report import build_report
from vpa.evaluate.report_files import write_report
from vpa.evaluate.run import EvalConfig, evaluate
from vpa.log.dataset import list_episodes

METHODS = {
    "two-block": ("vpa", "inverse-only", "batch-rl:positions,real-r,2k"),
    "block-wall": ("vpa", "vpa:hand", "inverse-only"),
    "rope-static": ("vpa", "inverse-only"),
    "rope-moving": ("vpa", "vpa:hand", "inverse-only"),
}


def _config(kit, suite: str, out: Path, methods: tuple[str, ...], **kw) -> EvalConfig:
    return EvalConfig(suite=suite, methods=methods, out=str(out), cigan=str(kit.cigan),
                      inverse=str(kit.inverse), classifier=str(kit.classifier),
                      dataset=str(kit.dataset), tasks=2, act=TEST_ACT, rl_preset="debug",
                      **kw)


@pytest.mark.parametrize("suite", sorted(METHODS))
def test_suite_end_to_end(suite: str, kits, tmp_path: Path) -> None:
    kit = kits(suite)
    out = tmp_path / "run"
    result = evaluate(_config(kit, suite, out, METHODS[suite], figure=suite == "block-wall"),
                      progress=False)
    hand = 2 if suite == "block-wall" else 1  # the rope's CIGAN has no noise: one candidate
    per_task = sum(hand if m == "vpa:hand" else 1 for m in METHODS[suite])
    assert result.ran == 2 * per_task and result.skipped == 0
    files = list_episodes(out / "executions")
    assert len(files) == 2 * per_task
    report = result.report
    table = report.table(suite)
    assert table.tasks == [f"{suite}-000", f"{suite}-001"]
    labels = {r.label for r in table.rows}
    assert labels == set(METHODS[suite])
    for r in table.rows:
        assert r.tasks == 2 and 0 <= r.success_rate <= 1 and r.l2_mean >= 0
        assert r.steps_mean <= TEST_ACT["max_steps"]
    if suite.startswith("rope"):
        assert report.row(suite, "vpa").plans_checked == 2
    if "vpa:hand" in labels:
        assert set(table.hand_selected) == {f"{suite}-000", f"{suite}-001"}
    # how each method ran, read back from its episodes
    ran = table.ran_with()
    assert ran["vpa"]["plan_tracker"] == [Path(kit.inverse).name]
    assert ran["vpa"]["max_steps"] == [TEST_ACT["max_steps"]]
    assert "goal_tracker" not in ran["vpa"]  # no final approach: the goal is never tracked
    assert ran["inverse-only"] == {"goal_tracker": [Path(kit.inverse).name],
                                   "max_steps": [TEST_ACT["max_steps"]],
                                   "stop_at_success": [True]}
    assert "| `inverse-only` | – | " in report.markdown()
    # event-sourced: delete the report, rebuild it from the episodes, same bytes
    produced = (out / "report.json").read_bytes()
    for name in ("report.json", "report.md", "report.png"):
        (out / name).unlink(missing_ok=True)
    write_report(build_report(out), figure=False)
    assert (out / "report.json").read_bytes() == produced
    assert (out / "report.md").read_text() == report.markdown()


def test_resume_skips_what_is_logged_and_refuses_another_config(kits, tmp_path: Path) -> None:
    kit = kits("block-wall")
    out = tmp_path / "run"
    first = evaluate(_config(kit, "block-wall", out, ("inverse-only",), report=False),
                     progress=False)
    assert (first.ran, first.skipped) == (2, 0)
    stamps = {p.name: p.stat().st_mtime_ns for p in list_episodes(out / "executions")}
    # a killed run left a .partial: moved aside, its execution rerun
    (out / "executions" / "block-wall-001-vpa.mcap.partial").write_bytes(b"\x89MCAP0\r\n")
    again = evaluate(_config(kit, "block-wall", out, ("inverse-only", "vpa"), report=False),
                     progress=False)
    assert (again.ran, again.skipped) == (2, 2)
    assert (out / "aborted" / "block-wall-001-vpa.mcap.partial").is_file()
    for p in list_episodes(out / "executions"):
        if p.name in stamps:
            assert p.stat().st_mtime_ns == stamps[p.name]  # never rewritten
    assert json.loads((out / "eval.json").read_text())["methods"] == ["inverse-only", "vpa"]
    with pytest.raises(SpecError, match="another config"):
        evaluate(_config(kit, "block-wall", out, ("vpa",), seed=3), progress=False)


def test_vpa_eval_command(kits, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    kit = kits("block-wall")
    out = tmp_path / "run"
    argv = ["eval", "block-wall", "--methods", "inverse-only", "--model",
            f"{kit.cigan},{kit.inverse}", "--out", str(out), "--tasks", "1",
            "--set", "act.max_steps=2", "--no-figure", "--json"]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["ran"] == 1 and data["report"]["executions"] == 1
    assert data["report"]["tables"][0]["rows"][0]["steps_mean"] <= 2
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["ran"] == 0
    goal = tmp_path / "goal"
    assert main([*argv[:argv.index("--out")], "--goal-inverse", str(kit.inverse), "--out",
                 str(goal), *argv[argv.index("--out") + 2:]]) == 0
    capsys.readouterr()
    assert json.loads((goal / "eval.json").read_text())["goal_inverse"] == str(kit.inverse)
    assert main(["eval", "block-wall", "--methods", "vpa", "--out", str(out)]) == 2
    assert "need --cigan RUN, --inverse RUN" in capsys.readouterr().err


def test_make_and_check_suite_commands(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bw.json"
    assert main(["eval", "--make-suite", "block-wall", "--seed", "4", "--tasks", "3",
                 "--write", str(path), "--json"]) == 0
    made = json.loads(capsys.readouterr().out)
    assert made["tasks"] == 3 and made["problems"] == []
    assert json.loads(path.read_text())["seed"] == 4
    assert main(["eval", "--check-suite", str(path)]) == 0
    assert "every constraint holds" in capsys.readouterr().out


def test_models_of_another_domain_are_refused(kits, tmp_path: Path) -> None:
    from vpa.errors import ModelError

    kit = kits("block-wall")
    with pytest.raises(ModelError, match="two-block tasks need models of two-block"):
        evaluate(_config(kit, "two-block", tmp_path / "run", ("inverse-only",)),
                 progress=False)


def test_a_rerun_may_add_a_model_run_but_not_change_one(tmp_path: Path) -> None:
    from vpa.evaluate.run import _check_resume

    (tmp_path / "eval.json").write_text(json.dumps(
        EvalConfig("block-wall", ("inverse-only",), str(tmp_path), inverse="inv").to_dict()))
    _check_resume(tmp_path, EvalConfig("block-wall", ("vpa",), str(tmp_path), cigan="c",
                                       inverse="inv"))
    with pytest.raises(SpecError, match="inverse"):
        _check_resume(tmp_path, EvalConfig("block-wall", ("vpa",), str(tmp_path), cigan="c",
                                           inverse="other"))


def test_a_folder_written_before_goal_inverse_resumes_and_refuses_adding_one(
        tmp_path: Path) -> None:
    from vpa.evaluate.run import _check_resume

    saved = EvalConfig("block-wall", ("inverse-only",), str(tmp_path), inverse="inv").to_dict()
    del saved["goal_inverse"]  # written before the field existed
    (tmp_path / "eval.json").write_text(json.dumps(saved))
    _check_resume(tmp_path, EvalConfig("block-wall", ("inverse-only",), str(tmp_path),
                                       inverse="inv"))
    # a goal tracker changes how inverse-only ran: not addable to a folder that has runs
    with pytest.raises(SpecError, match="goal_inverse"):
        _check_resume(tmp_path, EvalConfig("block-wall", ("inverse-only",), str(tmp_path),
                                           inverse="inv", goal_inverse="plain"))


def test_a_bad_act_setting_is_refused_before_the_folder_is_made(kits, tmp_path: Path) -> None:
    kit = kits("block-wall")
    out = tmp_path / "run"
    with pytest.raises(SpecError, match="reconstruct_observation 'maybe' is not one of auto, "
                                        "on, off"):
        cfg = _config(kit, "block-wall", out, ("vpa", "vpa:hand"))
        evaluate(EvalConfig.from_dict({**cfg.to_dict(), "act": {
            **TEST_ACT, "reconstruct_observation": "maybe"}}), progress=False)
    assert not out.exists()  # so the corrected rerun is not refused as "another config"


@pytest.mark.parametrize(("args", "match"), [
    (["--set", "act.bogus=1"], r"act: unknown key\(s\) 'bogus'; valid keys here: method, "),
    (["--set", "bogus=1"], r"eval config: unknown key\(s\) 'bogus'; valid keys here: suite, "),
    (["--tasks", "-1"], r"eval config: tasks must be >= 0, got -1$"),
    (["--set", "act.plan.alpha=nan"], r"act.plan: alpha must be a finite number, got nan$"),
    (["--set", "rl.iterations=0"], r"rl: iterations must be >= 1, got 0$"),
    (["--threads", "-2"], r"eval config: threads must be >= 0, got -2$"),
    (["--methods", "vpa+dijkstra"], r"unknown method 'vpa\+dijkstra'"),
])
def test_vpa_eval_refuses_a_bad_setting_in_one_line(
        args: list[str], match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["eval", "block-wall", "--cigan", "c", "--inverse", "i", "--out", str(out),
                 *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vpa eval: error: ") and err.count("\n") == 1
    assert re.search(match, err.strip()), err
    assert not out.exists()


def test_vpa_eval_without_methods_runs_the_best_configuration(
        kits, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    kit = kits("block-wall")
    out = tmp_path / "run"
    sets = [f"act.{k}={v}" for k, v in (("max_steps", 3), ("plan.waypoints", 2),
                                        ("plan.samples", 2), ("plan.encode.steps", 1))]
    argv = ["eval", "block-wall", "--cigan", str(kit.cigan), "--inverse", str(kit.inverse),
            "--classifier", str(kit.classifier), "--out", str(out), "--tasks", "1",
            "--no-figure", *[a for s in sets for a in ("--set", s)]]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "configuration of vpa+graph+final: vpa: planner graph, 2 samples, select auto, " \
           "final_approach on, reconstruct_observation off, steps_per_waypoint 3, " \
           "max_steps 3" in captured.err
    saved = json.loads((out / "eval.json").read_text())
    assert saved["methods"] == ["vpa+graph+final", "inverse-only"]
    assert EvalConfig.from_dict({k: v for k, v in saved.items() if k != "suite_name"})
    labels = {r.label for t in build_report(out).tables for r in t.rows}
    assert labels == {"vpa+graph+final", "inverse-only"}
    # the same folder with another setting: refused, naming the first key that differs
    assert main([*argv, "--set", "act.plan.graph.redraw_retries=5"]) == 2
    err = capsys.readouterr().err
    assert "another config (act.plan.graph.redraw_retries: None there, 5 now)" in err


def test_an_eval_json_of_the_flat_layout_is_read(tmp_path: Path) -> None:
    from vpa.evaluate.run import _check_resume, _saved_config

    (tmp_path / "eval.json").write_text(json.dumps({
        "suite": "block-wall", "methods": ["vpa"], "out": str(tmp_path), "cigan": "c",
        "inverse": "i", "act": {"max_steps": 80, "n_plan_samples": 4,
                                "plan_options": {"graph": {"redraw_retries": 3}}},
        "rl": {}, "suite_name": "block-wall"}))
    saved = _saved_config(tmp_path)
    assert saved is not None and saved.rl is None
    assert (saved.act.max_steps, saved.act.plan.samples, saved.act.plan.graph.redraw_retries) == (
        80, 4, 3)
    _check_resume(tmp_path, saved)
    with pytest.raises(SpecError, match=r"another config \(act.plan.samples: 4 there, 8 now\)"):
        _check_resume(tmp_path, saved.override(["act.plan.samples=8"]))
    (tmp_path / "eval.json").write_text("[1, 2]")
    with pytest.raises(SpecError, match=r"eval\.json is not an evaluation's config"):
        _check_resume(tmp_path, saved)


def test_an_out_folder_with_foreign_files_is_refused(kits, tmp_path: Path) -> None:
    from vpa.errors import DatasetError

    kit = kits("block-wall")
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("keep me")
    with pytest.raises(DatasetError, match=r"holds files that are not an evaluation's "
                                           r"\(thesis\.tex\)"):
        evaluate(_config(kit, "block-wall", out, ("inverse-only",)), progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]
