"""What the loaded models say about each other: a tracker trained on a CIGAN's image pairs."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from support.plan_kit import Kit, one_thread

from vpa.act import ActConfig, Models
from vpa.act.runs import run_provenance
from vpa.cli import main
from vpa.log import EpisodeReader
from vpa.log.dataset import list_episodes
from vpa.train import resolve, train


@pytest.fixture(scope="module")
def tracker(kit: Kit, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A debug inverse model trained on both images drawn by the kit's CIGAN."""
    out = tmp_path_factory.mktemp("tracker") / "run"
    with one_thread():
        train(resolve("inverse", str(kit.dataset), str(out), "debug", epochs=1,
                      cigan_model=str(kit.cigan), cigan_images="both"), progress=False)
    return out


def test_a_tracker_on_the_cigans_pairs_asks_for_reconstructed_observations(
        kit: Kit, tracker: Path, capsys: pytest.CaptureFixture[str]) -> None:
    prov = run_provenance(tracker)
    assert prov["cigan_images"] == "both" and len(prov["cigan_checkpoint_sha256"]) == 64
    assert "cigan_images" not in run_provenance(kit.inverse)  # trained on real images
    models = Models.load(str(kit.cigan), str(tracker))
    assert models.tracker_draws_both and models.tracker_mismatch() == ""
    assert ActConfig().for_models(models).reconstruct_observation == "on"
    asked = ActConfig(reconstruct_observation="off")
    assert asked.for_models(models).reconstruct_observation == "off"  # asked: kept
    plain = Models.load(str(kit.cigan), str(kit.inverse))
    assert not plain.tracker_draws_both
    assert ActConfig().for_models(plain).reconstruct_observation == "off"
    paper = ActConfig(method="inverse-only")
    assert paper.for_models(models).reconstruct_observation == "off"  # no plan to track
    assert capsys.readouterr().err == ""


def test_a_tracker_of_another_cigans_images_is_named(kit: Kit, tracker: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    other = tmp_path / "other-cigan"
    shutil.copytree(kit.cigan, other)
    ckpt = other / "checkpoints" / "last.pt"
    ckpt.write_bytes(ckpt.read_bytes() + b"\0")  # another checkpoint (torch ignores the tail)
    models = Models.load(str(other), str(tracker))
    assert "trained on the images of another CIGAN checkpoint" in models.tracker_mismatch()
    out = tmp_path / "act"
    assert main(["act", "--domain", "block-wall", "--seed", "2", "--cigan", str(other),
                 "--inverse", str(tracker), "--planner", "interpolate", "--waypoints", "2",
                 "--samples", "2", "--max-steps", "1", "--set", "plan.encode.steps=1",
                 "--out", str(out)]) == 0
    assert capsys.readouterr().err.startswith("warning: the inverse model ")


def test_vpa_act_turns_it_on_by_itself_and_off_when_asked(
        kit: Kit, tracker: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = ["act", "--domain", "block-wall", "--seed", "2", "--cigan", str(kit.cigan),
            "--inverse", str(tracker), "--planner", "interpolate", "--waypoints", "2",
            "--samples", "2", "--max-steps", "2", "--set", "plan.encode.steps=1"]
    for flag, want in (("auto", "on"), ("off", "off")):
        out = tmp_path / flag
        assert main([*base, "--reconstruct-observation", flag, "--out", str(out)]) == 0
        (ep,) = list_episodes(out)
        assert EpisodeReader(ep).facts.extra["act_config"]["reconstruct_observation"] == want
        err = capsys.readouterr().err
        said = ("configuration: vpa: planner interpolate, 2 samples, select auto, "
                f"final_approach on, reconstruct_observation {want},")
        assert said in err


def test_vpa_eval_turns_it_on_by_itself(kit: Kit, tracker: Path, tmp_path: Path) -> None:
    from vpa.evaluate.run import EvalConfig, evaluate

    act = {"max_steps": 2, "plan": {"waypoints": 2, "samples": 2,
                                    "encode": {"restarts": 1, "steps": 1}}}
    for name, extra in (("auto", {}), ("off", {"reconstruct_observation": False})):
        out = tmp_path / name
        evaluate(EvalConfig("block-wall", ("vpa",), str(out), cigan=str(kit.cigan),
                            inverse=str(tracker), tasks=1, act={**act, **extra},
                            figure=False), progress=False)
        (ep,) = list_episodes(out / "executions")
        got = EpisodeReader(ep).facts.extra["act_config"]["reconstruct_observation"]
        assert got == ("on" if name == "auto" else "off")
