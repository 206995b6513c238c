"""tools/results.py: docs/results.md regenerated from runs, every figure from a report."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support.plan_kit import one_thread
from support.tool_kit import load_tool

from vpa.experiments.runner import run_experiment
from vpa.experiments.spec import load_experiment


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("results") / "demo"
    exp = load_experiment("demo", preset="debug", sets=[
        "eval.tasks=1", 'eval.methods=["vpa+graph+final", "vpa", "inverse-only"]',
        "replay_tasks=0"])
    with one_thread():
        run_experiment(exp, out, say=lambda _: None, progress=False)
    return out


def test_results_from_a_run(demo_run: Path, tmp_path: Path) -> None:
    results = load_tool("results")
    target = tmp_path / "results.md"
    assert results.main([str(demo_run.parent), "--out", str(target)]) == 0
    text = target.read_text()
    assert "## The demo" in text and "Not yet run at this commit" in text
    assert "vpa+graph+final" not in text  # a debug run is left out by default
    assert results.main([str(demo_run), "--debug", "--out", str(target)]) == 0
    text = target.read_text()
    report = json.loads((demo_run / "eval" / "report.json").read_text())
    run = json.loads((demo_run / "run.json").read_text())
    assert f"commit `{run['commit']['sha'][:12]}`" in text
    assert "[`experiments/demo.toml`](../experiments/demo.toml)" in text
    assert "`vpa run demo --preset debug --set eval.tasks=1" in text
    rows = {r["label"]: r for r in report["tables"][0]["rows"]}
    demo = text.split("## The demo")[1].split("\n## ")[0]
    order = [line.split("`")[1] for line in demo.splitlines() if line.startswith("| ")
             and "`" in line]
    assert order == ["vpa+graph+final", "vpa", "inverse-only"]  # the experiment's order
    vpa = rows["vpa"]
    assert (f"| `vpa` | {vpa['l2_mean']:.3f} ± {vpa['l2_std']:.3f} | "
            f"{100 * vpa['success_rate']:.0f}%") in demo
    for name in ("two-block", "block-wall", "rope-static", "rope-moving"):
        assert f"`vpa run {name}`" in text  # not run: the command that makes it
    assert results.main([str(demo_run), "--debug", "--out", str(target), "--check"]) == 0
    target.write_text(text + "typed by hand\n")
    assert results.main([str(demo_run), "--debug", "--out", str(target), "--check"]) == 1


def test_results_refuses_a_folder_that_is_not_a_run(tmp_path: Path) -> None:
    (tmp_path / "run.json").write_text("{}")
    with pytest.raises(SystemExit, match=r"not a finished experiment run"):
        load_tool("results").main([str(tmp_path), "--out", str(tmp_path / "r.md")])
