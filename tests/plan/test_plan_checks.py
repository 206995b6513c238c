"""Rope plan plausibility on images: one piece, off the obstacles, the rope's length."""

from __future__ import annotations

from pathlib import Path

from support.evalkit import rope_context, rope_image, write_rope_execution

from vpa.evaluate.executions import read_outcome
from vpa.evaluate.metrics import summarize
from vpa.plan.checks import check_plan

START = rope_image([(4, 32), (50, 32)])  # a straight rope between the two obstacles
BENT = rope_image([(4, 32), (25, 30), (40, 38)])
BROKEN = rope_image([(4, 32), (20, 32)]) | rope_image([(30, 32), (48, 32)])
THROUGH = rope_image([(4, 32), (20, 32), (33, 15), (40, 20)])  # across the top obstacle
SHORT = rope_image([(4, 32), (20, 32)])


def test_a_plausible_plan() -> None:
    check = check_plan([START, BENT], START, rope_context())
    assert check.plausible and check.failures == ()
    assert 0.7 < check.waypoints[1].length_ratio < 1.3


def test_each_check_fails_on_its_own() -> None:
    broken = check_plan([START, BROKEN], START, rope_context())
    assert not broken.connected and broken.clear and not broken.plausible
    assert broken.waypoints[1].pieces == 2
    through = check_plan([THROUGH], START, rope_context())
    assert through.connected and not through.clear and through.waypoints[0].overlap_px > 5
    short = check_plan([SHORT], START, rope_context())
    assert short.connected and short.clear and not short.length_ok
    assert short.failures == ("waypoint 0: length",)


def test_no_obstacle_check_without_context() -> None:
    assert check_plan([THROUGH], START, None).clear


def test_plausibility_rates_from_rope_executions(tmp_path: Path) -> None:
    write_rope_execution(tmp_path, "r0", [START, BENT], START, success=True, final=0.01)
    write_rope_execution(tmp_path, "r1", [START, BENT], START, success=False, final=0.2)
    write_rope_execution(tmp_path, "r2", [START, BROKEN], START, success=True, final=0.02)
    write_rope_execution(tmp_path, "r3", [START, THROUGH], START, success=False, final=0.3)
    outcomes = [read_outcome(p) for p in sorted(tmp_path.glob("*.mcap"))]
    assert [o.plausible for o in outcomes] == [True, True, False, False]
    s = summarize("vpa", outcomes)
    assert (s.plans_checked, s.plausible, s.plausible_rate) == (4, 2, 0.5)
    assert (s.successes_of_plausible, s.success_of_plausible) == (1, 0.5)
    assert s.success_rate == 0.5
