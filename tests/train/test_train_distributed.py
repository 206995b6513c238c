"""Training on 2 CPU processes (DDP, gloo) follows one process with the same global batch."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from support.train_kit import debug_config

from vpa.train import train
from vpa.train.checkpoint import CKPT_DIR, LAST


def _vpa_train(*args: str | Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "vpa", "train", *map(str, args)],
                          capture_output=True, text=True, timeout=300, env=env)


def _params(run: Path) -> dict[str, torch.Tensor]:
    payload = torch.load(run / CKPT_DIR / LAST, map_location="cpu", weights_only=True)
    return payload["model"]


pytestmark = pytest.mark.distributed


@pytest.mark.parametrize("model", ["inverse", "cigan"])
def test_two_processes_reach_the_parameters_of_one(model: str, block_wall: Path,
                                                   tmp_path: Path) -> None:
    data = tmp_path / "data"
    shutil.copytree(block_wall, data)  # the index is rebuilt there by rank 0 if needed
    one = train(debug_config(model, data, tmp_path / "one"), progress=False)
    run = _vpa_train(model, data, "--preset", "debug", "--threads", "1", "--out",
                     tmp_path / "two", "--nproc", "2", "--json")
    assert run.returncode == 0, run.stderr[-3000:]
    shown = json.loads(run.stdout)  # rank 0 alone prints
    assert shown["steps"] == one.steps == 6
    a, b = _params(tmp_path / "one"), _params(tmp_path / "two")
    assert sorted(a) == sorted(b)
    for k in a:  # Adam amplifies float noise where a gradient is ~0: an absolute floor
        np.testing.assert_allclose(b[k].double().numpy(), a[k].double().numpy(), rtol=1e-4,
                                   atol=5e-5, err_msg=k)
    early = train(debug_config(model, data, tmp_path / "early", epochs=1,
                               max_steps_per_epoch=1), progress=False)
    assert early.steps == 1
    z = _params(tmp_path / "early")
    floats = [k for k in a if a[k].is_floating_point()]
    apart = sum(float((b[k].double() - a[k].double()).norm() ** 2) for k in floats) ** 0.5
    trained = sum(float((a[k].double() - z[k].double()).norm() ** 2) for k in floats) ** 0.5
    assert trained > 0 and apart < 1e-3 * trained, (apart, trained)
    assert json.loads((tmp_path / "two" / "result.json").read_text())["steps"] == 6
    assert (tmp_path / "two" / "metrics.parquet").is_file()


def test_a_distributed_run_resumes(block_wall: Path, tmp_path: Path) -> None:
    data = tmp_path / "data"
    shutil.copytree(block_wall, data)
    args = ("inverse", data, "--preset", "debug", "--threads", "1", "--out", tmp_path / "run",
            "--nproc", "2", "--json")
    assert _vpa_train(*args, "--epochs", "1").returncode == 0
    again = _vpa_train(*args, "--epochs", "2")
    assert again.returncode == 0, again.stderr[-3000:]
    shown = json.loads(again.stdout)
    assert (shown["resumed_from_epoch"], shown["steps"]) == (1, 6)
    one = train(debug_config("inverse", data, tmp_path / "one"), progress=False)
    a, b = _params(tmp_path / "one"), _params(tmp_path / "run")
    for k in a:
        np.testing.assert_allclose(b[k].double().numpy(), a[k].double().numpy(), rtol=1e-4,
                                   atol=5e-5, err_msg=k)
    assert one.steps == 6
    bad = _vpa_train("inverse", data, "--preset", "debug", "--batch-size", "7", "--out",
                     tmp_path / "odd", "--nproc", "2")
    assert bad.returncode != 0
    assert "batch_size 7 does not split over 2 processes; use a multiple of 2" in bad.stderr
