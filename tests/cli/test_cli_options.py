"""The command line reads its flags from the config dataclasses, without loading torch."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from vpa.act.config import ActConfig
from vpa.cli import make_parser
from vpa.config import field_help
from vpa.plan.config import PlanConfig

REPO = Path(__file__).resolve().parents[2]


def test_building_the_parser_loads_neither_torch_nor_the_simulator() -> None:
    code = ("import sys, vpa.cli; vpa.cli.make_parser(); "
            "print(sorted(m for m in ('torch', 'pybullet') if m in sys.modules))")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True, cwd=REPO)
    assert out.stdout.strip() == "[]"


def _help(command: str, capsys: pytest.CaptureFixture[str]) -> str:
    parser, _ = make_parser()
    with pytest.raises(SystemExit):
        parser.parse_args([command, "--help"])
    return " ".join(capsys.readouterr().out.split())


def test_help_and_choices_come_from_the_dataclasses(capsys: pytest.CaptureFixture[str]) -> None:
    act = _help("act", capsys)
    assert " ".join(field_help(ActConfig, "replan").split()) in act
    assert "--planner {interpolate,astar,graph,graph-frames}" in act
    assert "--reconstruct-observation {auto,on,off}" in act
    assert f"(default: {PlanConfig().samples})" in act
    train = _help("train", capsys)
    assert "--preset {debug,small,paper}" in train and "--symmetries {none,d4,domain}" in train
    assert "--set KEY=VALUE" in train and "net.z_dim=0" in train
    ev = _help("eval", capsys)
    assert "default: best,inverse-only" in ev and "act.plan.graph.redraw_retries=20" in ev
