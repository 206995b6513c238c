"""The report: tables from the episodes alone, the paper beside them, rebuilt identically."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support.evalkit import write_execution

from vpa.cli import main
from vpa.errors import DatasetError
from vpa.evaluate.report import build_report
from vpa.evaluate.report_files import write_report


def _run(tmp_path: Path) -> Path:
    ex = tmp_path / "run" / "executions"
    ex.mkdir(parents=True)
    for i, final in enumerate((0.1, 0.3, 0.8)):
        task = f"block-wall-{i:03d}"
        write_execution(ex, task, method="inverse-only", distances=(1.2, final + 0.3))
        write_execution(ex, task, method="vpa", distances=(1.2, 0.8, final))
        for k in range(2):
            write_execution(ex, task, method="vpa", select=f"index:{k}",
                            distances=(1.2, final + 0.1 * k))
        write_execution(ex, f"two-block-{i:03d}", domain="two-block",
                        method="batch-rl:positions,real-r,2k", distances=(1.0, 0.6),
                        extra={"act_config": {"method": "batch-rl:positions,real-r,2k",
                                              "data": {"transitions": 100,
                                                       "available_transitions": 100}}})
    return tmp_path / "run"


def test_tables_and_paper_numbers(tmp_path: Path) -> None:
    report = build_report(_run(tmp_path))
    bw = report.table("block-wall")
    assert [r.label for r in bw.rows] == ["inverse-only", "vpa:hand", "vpa"]  # Table II order
    assert report.row("block-wall", "vpa").successes == 2
    assert report.row("block-wall", "vpa:hand").l2_mean == pytest.approx(0.4)
    assert report.row("block-wall", "inverse-only").success_rate == pytest.approx(1 / 3)
    assert {v["candidate"] for v in bw.hand_selected.values()} == {0}
    md = report.markdown()
    assert "| VPA (hand-selected) | `vpa:hand` | 3 | 0.400 ± 0.294 | 67% ± 27% | " \
           "0.083 ± 0.192 | 95% |" in md
    assert "the paper's Table II" in md and "the paper's Table I" in md
    assert "| Batch RL (positions, real r, 2k) | `batch-rl:positions,real-r,2k` | 3 |" in md
    # asked for 2k, trained on 100: said plainly
    assert any("fewer than the 2000" in w for w in report.warnings)


def test_report_rebuilt_from_the_episodes_is_identical(tmp_path: Path) -> None:
    run = _run(tmp_path)
    paths = write_report(build_report(run), figure=False)
    first = paths["json"].read_bytes()
    for p in paths.values():
        p.unlink()
    again = write_report(build_report(run), figure=False)
    assert again["json"].read_bytes() == first
    data = json.loads(first)
    assert data["executions"] == 15 and len(data["outcomes"]) == 15
    assert data["tables"][0]["rows"][0]["paper"]["success_rate"] == 0.45


def test_vpa_report_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = _run(tmp_path)
    assert main(["report", str(run)]) == 0
    out = capsys.readouterr().out
    assert "## block-wall (block-wall, 3 tasks)" in out
    png = run / "report.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert json.loads((run / "report.json").read_text())["run"] == "run"
    assert main(["report", str(run), "--json", "--no-figure"]) == 0
    assert json.loads(capsys.readouterr().out)["executions"] == 15


def test_report_of_a_missing_run(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no such run folder"):
        build_report(tmp_path / "nothing")
    assert main(["report", str(tmp_path / "nothing")]) == 2


def test_report_of_a_folder_without_executions(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty"
    (empty / "executions").mkdir(parents=True)
    (empty / "executions" / "a.mcap.partial").write_bytes(b"x")
    assert main(["report", str(empty)]) == 2
    err = capsys.readouterr().err
    assert err == (f"vpa report: error: {empty / 'executions'}: no execution episodes (*.mcap) "
                   "(only 1 .partial file(s) of a killed run); a report needs the --out folder "
                   "of a `vpa eval` that ran (or its executions/)\n")
    assert sorted(p.name for p in empty.iterdir()) == ["executions"]  # no report written


def test_eval_out_must_be_new_empty_or_an_evaluation(tmp_path: Path) -> None:
    from vpa.evaluate.report import check_out_folder

    check_out_folder(tmp_path / "new")
    run = _run(tmp_path)  # an evaluation's folder: resumable
    check_out_folder(run, ("eval.json", "aborted"))
    (run / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match=r"--out .*run: holds files that are not an "
                                           r"evaluation's \(notes\.txt\); give a new or empty"):
        check_out_folder(run, ("eval.json", "aborted"))
    with pytest.raises(DatasetError, match=r"exists and is not a folder"):
        check_out_folder(run / "notes.txt")
