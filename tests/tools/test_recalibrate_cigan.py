"""tools/recalibrate_cigan.py: a copy of an old run whose eval mode decodes real frames."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from support.plan_kit import one_thread, trained_models
from support.tool_kit import load_tool

from vpa.train.checkpoint import load_model


def test_copy_gets_fresh_statistics_and_the_original_is_untouched(
        tmp_path_factory: pytest.TempPathFactory, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    tool = load_tool("recalibrate_cigan")
    with one_thread():
        kit = trained_models(tmp_path_factory.getbasetemp())
        last = kit.cigan / "checkpoints" / "last.pt"
        before = last.read_bytes()
        model = load_model(kit.cigan)
        for name, buf in model.named_buffers():  # stale statistics, as before the change
            if name.endswith("running_mean"):
                buf.fill_(3.0)
        payload = torch.load(last, weights_only=True)
        payload["model"] = model.state_dict()
        old = tmp_path / "old"
        import shutil

        shutil.copytree(kit.cigan, old)
        torch.save(payload, old / "checkpoints" / "last.pt")
        out = tmp_path / "new"
        assert tool.main([str(old), str(kit.dataset), "--out", str(out)]) == 0
        got = json.loads(capsys.readouterr().out)
        assert got["held_out_l1_after"] < got["held_out_l1_before"]
        assert last.read_bytes() == before
        fixed = load_model(out)
        means = {n: float(b.abs().max()) for n, b in fixed.named_buffers()
                 if n.endswith("running_mean")}
        assert all(v != 3.0 for n, v in means.items() if n.startswith(("posterior", "generator")))
        assert all(v == 3.0 for n, v in means.items() if n.startswith("discriminator"))
        assert json.loads((out / "config.json").read_text())["out"] == str(out)
        assert not (tmp_path / "new.partial").exists()
        # never over an existing folder
        assert tool.main([str(old), str(kit.dataset), "--out", str(out)]) == 2
        assert "exists" in capsys.readouterr().err
