"""tools/tracking_probe.py: the block's direction in images, against the tracker's action."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support.plan_kit import one_thread, trained_models
from support.tool_kit import ROOT, load_tool

from vpa.act import ActConfig, Models, run_task
from vpa.evaluate.suites import load_suite
from vpa.sim import make_env


def test_centroid_and_sign_follow_the_env_axes() -> None:
    tool = load_tool("tracking_probe")
    with make_env("block-wall") as env:
        env.reset(seed=0)
        env.set_state(np.array([-0.4, 0.4]))
        a = env.observe()
        env.set_state(np.array([-0.2, 0.2]))  # +x, -y in the env
        b = env.observe()
    ca, cb = tool.block_centroid(a), tool.block_centroid(b)
    assert ca is not None and cb is not None
    moved = cb - ca
    assert moved[0] > 5 and moved[1] > 5  # image x right, image y down
    # an action +x, -y agrees on both axes; its opposite on neither; a still axis is left out
    assert tool.agreement(np.array([0.05, -0.05]), moved, 1.0) == [True, True]
    assert tool.agreement(np.array([-0.05, 0.05]), moved, 1.0) == [False, False]
    assert tool.agreement(np.array([0.05, 0.05]), np.array([6.0, 0.2]), 1.0) == [True]
    assert tool.block_centroid(np.zeros((64, 64, 3), np.uint8)) is None


def test_probe_of_logged_executions_and_its_errors(
        tmp_path_factory: pytest.TempPathFactory, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    tool = load_tool("tracking_probe")
    with one_thread():
        kit = trained_models(tmp_path_factory.getbasetemp())
        models = Models.load(str(kit.cigan), str(kit.inverse))
        run = tmp_path / "eval"
        cfg = ActConfig.from_dict({
            "steps_per_waypoint": 2, "max_steps": 6, "stop_at_success": False,
            "final_approach": False,
            "plan": {"planner": "interpolate", "waypoints": 3, "samples": 2,
                     "encode": {"restarts": 1, "steps": 1}}})
        extra = {"evaluation": {"method": "vpa", "candidate": -1, "suite": "block-wall"}}
        for task in load_suite(ROOT / "suites/block-wall.json").tasks[:2]:
            run_task(task, models, cfg, run / "executions", extra=extra)
        argv = [str(run), "--method", "vpa", "--inverse", str(kit.inverse)]
        assert tool.main([*argv, "--cigan", str(kit.cigan), "--reconstruct"]) == 0
        out = capsys.readouterr().out
        got = json.loads(out.splitlines()[-1])
        assert got["episodes"] == 2 and got["reconstruct"] is True
        for key in ("imagined", "real"):
            share = got["agreement"][key]["share"]
            assert got["agreement"][key]["axes"] == 0 or 0.0 <= share <= 1.0
        assert "| the imagined waypoint |" in out
        assert tool.main([*argv[:2], "vpa+graph", *argv[3:]]) == 2
        assert "no execution of method 'vpa+graph'" in capsys.readouterr().err
        assert tool.main([*argv, "--reconstruct"]) == 2
        assert "--reconstruct needs --cigan RUN" in capsys.readouterr().err


def test_two_block_compare_names_the_block_that_moves() -> None:
    tool = load_tool("tracking_probe")
    palette = tool.PALETTES["two-block"]
    with make_env("two-block") as env:
        env.reset(seed=0)
        env.set_state(np.array([-0.4, 0.4, 0.4, -0.4]))
        a = env.observe()
        env.set_state(np.array([-0.4, 0.4, 0.2, -0.2]))  # block 1: -x, +y in the env
        b = env.observe()
    axes, block = tool.compare(np.array([1.0, -0.1, 0.1]), a, b, palette, 1.0)
    assert axes == [True, True] and block == [True]
    axes, block = tool.compare(np.array([0.0, 0.1, -0.1]), a, b, palette, 1.0)
    assert axes == [False, False] and block == [False]  # the other block, the wrong way
    assert tool.compare(np.array([1.0, 0.0, 0.0]), a, a, palette, 1.0) == ([], [])
