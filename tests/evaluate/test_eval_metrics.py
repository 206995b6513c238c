"""Metrics over synthetic execution episodes: the numbers the paper's tables report."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from support.evalkit import write_execution

from vpa.evaluate.executions import read_outcome, read_outcomes
from vpa.evaluate.metrics import best_candidates, binomial_std, bootstrap_ci, rows_of, summarize

FINALS = {"t0": 0.1, "t1": 0.45, "t2": 0.9, "t3": 1.3}  # two successes, two failures


def _suite(folder: Path) -> None:
    for task, final in FINALS.items():
        write_execution(folder, task, method="inverse-only", distances=(1.5, final))
        write_execution(folder, task, method="vpa", distances=(1.5, 1.0, final / 2))
        for k, extra in enumerate((0.3, 0.0, 0.3)):  # candidate 1 is the best
            write_execution(folder, task, method="vpa", select=f"index:{k}",
                            distances=(1.5, final / 2 + extra))


def test_summary_numbers(tmp_path: Path) -> None:
    _suite(tmp_path)
    ex = read_outcomes(tmp_path)
    assert len(ex.outcomes) == 4 * 5 and not ex.skipped
    rows = rows_of(ex.outcomes)
    assert sorted(rows) == ["inverse-only", "vpa", "vpa:hand"]
    inv = summarize("inverse-only", rows["inverse-only"])
    d = np.array(list(FINALS.values()))
    assert inv.tasks == 4 and inv.successes == 2 and inv.success_rate == 0.5
    assert inv.l2_mean == pytest.approx(d.mean()) and inv.l2_std == pytest.approx(d.std())
    assert inv.success_std == pytest.approx(math.sqrt(0.25 / 4))
    assert inv.steps_mean == 1.0 and inv.incomplete == 0
    vpa = summarize("vpa", rows["vpa"])
    assert vpa.successes == 3 and vpa.l2_mean == pytest.approx((d / 2).mean())
    assert vpa.steps_mean == 2.0


def test_hand_selected_takes_the_best_candidate_per_task(tmp_path: Path) -> None:
    _suite(tmp_path)
    hand = rows_of(read_outcomes(tmp_path).outcomes)["vpa:hand"]
    assert [o.candidate for o in hand] == [1, 1, 1, 1]
    assert [o.final_distance for o in hand] == pytest.approx([f / 2 for f in FINALS.values()])
    s = summarize("vpa:hand", hand)
    assert s.successes == 3 and s.tasks == 4


def test_best_candidate_ties_go_to_the_smallest_k(tmp_path: Path) -> None:
    for k in (2, 0, 1):
        write_execution(tmp_path, "t0", select=f"index:{k}", distances=(1.0, 0.4))
    best = best_candidates(read_outcomes(tmp_path).outcomes)
    assert best["t0"].candidate == 0


def test_outcome_fields_from_the_episode(tmp_path: Path) -> None:
    p = write_execution(tmp_path, "t7", method="vpa", select="index:2", planner="astar",
                        distances=(2.0, 1.0, 0.2), suite="block-wall-hard")
    o = read_outcome(p)
    assert (o.task_id, o.suite, o.domain, o.label, o.candidate) == (
        "t7", "block-wall-hard", "block-wall", "vpa+astar:hand", 2)
    assert o.success and o.final_distance == 0.2 and o.start_distance == 2.0
    assert o.steps == 2 and o.reason == "success" and o.complete and o.plans == 0


def test_an_episode_without_done_counts_with_its_last_distance(tmp_path: Path) -> None:
    write_execution(tmp_path, "t0", distances=(1.0, 0.7, 0.4), done=False)
    write_execution(tmp_path, "t1", distances=(1.0, 0.7, 0.6), done=False)
    (tmp_path / "t2-x.mcap.partial").write_bytes(b"")
    ex = read_outcomes(tmp_path)
    o0, o1 = ex.outcomes
    assert (o0.success, o0.final_distance, o0.reason, o0.complete) == (True, 0.4, "incomplete",
                                                                     False)
    assert not o1.success and ex.partials == ["t2-x.mcap.partial"]
    assert summarize("vpa", ex.outcomes).incomplete == 2


def test_a_labelled_episode_is_skipped_with_the_reason(tmp_path: Path, make_episode) -> None:
    make_episode(tmp_path, stream="labelled", episode_id="data-0")
    write_execution(tmp_path, "t0")
    ex = read_outcomes(tmp_path)
    assert len(ex.outcomes) == 1
    assert ex.skipped and "not an execution" in ex.skipped[0]


def test_binomial_and_bootstrap() -> None:
    assert binomial_std(9, 10) == pytest.approx(math.sqrt(0.9 * 0.1 / 10))
    assert binomial_std(0, 0) == 0.0
    lo, hi = bootstrap_ci([1.0] * 9 + [0.0])
    assert 0.6 <= lo <= 0.9 <= hi <= 1.0
    assert bootstrap_ci([1.0, 0.0, 1.0]) == bootstrap_ci([1.0, 0.0, 1.0])  # seeded
