"""``vpa train``: what it produces, and what it refuses with one clear line (exit code 2)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Any

import pytest
from support.train_kit import debug_config, record_into, synthetic

from vpa.cli import main
from vpa.data.build import build_index
from vpa.data.index import file_sha256
from vpa.errors import ModelError, SpecError, TrainError
from vpa.models.common import ACTION
from vpa.train import resolve, train
from vpa.train.checkpoint import load_model


def config_of(run: str) -> Any:
    """The model config of a run's last checkpoint."""
    model: Any = load_model(run)
    return model.config


def vpa_train(*args: str) -> list[str]:
    return ["train", *args, "--preset", "debug", "--threads", "1"]


def test_cli_trains_and_prints_json(block_wall: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    code = main(vpa_train("inverse", str(block_wall), "--out", str(run), "--epochs", "1",
                          "--set", "net.dropout=0.25", "--json"))
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["model"], out["epochs"], out["steps"], out["run_dir"]) == ("inverse", 1, 3,
                                                                           str(run))
    assert set(out["final"]) == {"action_rmse", "mean_action_rmse"}
    model: Any = load_model(run)
    assert model.config.dropout == 0.25  # --set reached the model
    assert model.config.head_dims == (2,)  # block-wall: one (dx, dy) head, no choice
    assert model.config.action_high == pytest.approx((0.05, 0.05))


def test_inverse_refuses_a_dataset_without_labelled_episodes(
        make_episode, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = synthetic(make_episode, tmp_path / "obs", {"observation": 3})
    run = tmp_path / "run"
    with pytest.raises(TrainError, match="inverse model needs labelled episodes"):
        train(debug_config("inverse", data, run), progress=False)
    assert main(vpa_train("inverse", str(data), "--out", str(run))) == 2
    err = capsys.readouterr().err
    assert err.startswith("vpa train: error: ") and "needs labelled episodes" in err
    assert err.count("\n") == 1
    assert not run.exists()  # a refused job leaves no run directory behind
    # the same data trains the models that read every stream
    assert train(debug_config("vae", data, tmp_path / "vae"), progress=False).steps > 0


def test_c3igan_refuses_a_dataset_without_context(
        make_episode, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = synthetic(make_episode, tmp_path / "plain", {"labelled": 2, "observation": 2})
    run = tmp_path / "run"
    with pytest.raises(TrainError, match=r"C3IGAN \(context=true\) needs context images"):
        train(debug_config("cigan", data, run, net={"context": True}),
              progress=False)
    code = main(vpa_train("cigan", str(data), "--out", str(run), "--set", "net.context=true"))
    assert code == 2
    assert "needs context images" in capsys.readouterr().err
    assert not run.exists()


def test_context_is_on_where_walls_move(walls: Path, block_wall: Path, tmp_path: Path) -> None:
    moved = train(debug_config("cigan", walls, tmp_path / "walls", epochs=1), progress=False)
    fixed = train(debug_config("cigan", block_wall, tmp_path / "fixed", epochs=1),
                  progress=False)
    assert config_of(moved.run_dir).context
    assert not config_of(fixed.run_dir).context


def test_c3igan_refuses_episodes_without_context(walls: Path, make_episode,
                                                 tmp_path: Path) -> None:
    data = tmp_path / "mixed"
    shutil.copytree(walls, data)
    make_episode(data, stream="observation", steps=4, domain="block-wall", size=64,
                 episode_id="no-context")
    with pytest.raises(TrainError, match=r"needs a context image in every episode; 1 have "
                                         r"none, e\.g\. 'no-context'"):
        train(debug_config("cigan", data, tmp_path / "run"), progress=False)
    plain = train(debug_config("cigan", data, tmp_path / "plain", epochs=1,
                               net={"context": False}), progress=False)
    assert not config_of(plain.run_dir).context


@pytest.mark.parametrize(("args", "match"), [
    (["qnet"], r"model 'qnet' is not one of cigan, inverse, classifier, vae, tracker"),
    (["gan"], "model 'gan' is not one of"),
    (["vae", "--preset", "huge"], r"preset 'huge' is not one of debug, paper, small"),
    (["vae", "--set", "latent=3"], r"train config: unknown key\(s\) 'latent'; valid keys here: "
                                   r"model, dataset, out, preset, epochs"),
    (["vae", "--set", "net.latent=3"], r"net: unknown key\(s\) 'latent'; valid keys here: "
                                       r"channels, width, latent_dim, beta$"),
    (["vae", "--set", "net.width=-1"], r"net: width must be >= 1, got -1"),
    (["vae", "--set", "latent_dim"], "--set 'latent_dim': expected KEY=VALUE"),
    (["vae", "--cigan", "runs/x"], "--cigan is for the classifier"),
    (["vae", "--lr", "nan"], r"train config: lr must be a finite number, got nan$"),
    (["vae", "--lr", "inf"], r"lr must be a finite number, got inf$"),
    (["vae", "--threads", "-2"], r"train config: threads must be >= 0, got -2$"),
    (["vae", "--epochs", "1.5"], r"epochs must be an integer, got 1.5$"),
    (["vae", "--device", "tpu"], r"device 'tpu' is not one of cpu, cuda, auto$"),
    (["tracker"], r"the tracker learns from a CIGAN's images: vpa train tracker DATA --cigan"),
])
def test_bad_job_is_one_clear_line(args: list[str], match: str, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "no-such-dataset"  # checked before any data is read
    argv = ["train", args[0], str(missing), "--out", str(tmp_path / "run"), *args[1:]]
    if "--preset" not in args:
        argv += ["--preset", "debug"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("vpa train: error: ") and err.count("\n") == 1
    assert re.search(match, err), err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(("model", "preset", "overrides", "error", "match"), [
    ("qnet", "debug", {}, SpecError, "model 'qnet' is not one of"),
    ("vae", "huge", {}, SpecError, "preset 'huge'"),
    ("vae", "debug", {"width": 4, "latent": 3}, SpecError,
     r"net: unknown key\(s\) 'latent'; valid keys here: channels, width, latent_dim, beta"),
])
def test_bad_job_raises_typed_errors(model: str, preset: str, overrides: dict, error: type,
                                     match: str, tmp_path: Path) -> None:
    with pytest.raises(error, match=match):
        train(resolve(model, str(tmp_path / "none"), str(tmp_path / "run"), preset,
                      net=overrides), progress=False)


def test_refuses_a_directory_that_is_not_a_run(block_wall: Path, tmp_path: Path) -> None:
    other = tmp_path / "photos"
    other.mkdir()
    (other / "cat.png").write_bytes(b"meow")
    with pytest.raises(TrainError, match=r"is not a vpa run \(no config.json\)"):
        train(debug_config("vae", block_wall, other), progress=False)
    assert sorted(p.name for p in other.iterdir()) == ["cat.png"]  # untouched
    (other / "config.json").write_text("{not json")
    with pytest.raises(TrainError, match="is not a vpa training run"):
        train(debug_config("vae", block_wall, other), progress=False)
    (other / "config.json").write_text(json.dumps({"learning_rate": 1}))
    with pytest.raises(TrainError, match="is not a vpa training run"):
        train(debug_config("vae", block_wall, other), progress=False)
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(TrainError, match="is a file, not a run directory"):
        train(debug_config("vae", block_wall, afile), progress=False)


def test_non_finite_loss_is_a_train_error(block_wall: Path, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    run = tmp_path / "run"
    train(debug_config("inverse", block_wall, run, epochs=1), progress=False)
    good = load_model(run).state_dict()
    import vpa.models.inverse as inverse

    real = inverse.losses

    def poisoned(model: Any, batch: dict[str, Any]) -> Any:
        return real(model, {**batch, ACTION: batch[ACTION] * float("nan")})

    monkeypatch.setattr(inverse, "losses", poisoned)
    with pytest.raises(TrainError, match=r"non-finite \['loss', 'mse'\] at epoch 1 step 3"):
        train(debug_config("inverse", block_wall, run, epochs=2), progress=False)
    kept = load_model(run).state_dict()  # the last good checkpoint is kept
    assert all((kept[k] == good[k]).all() for k in good)


def test_classifier_draws_negatives_from_a_cigan_run(block_wall: Path, tmp_path: Path) -> None:
    gan = train(debug_config("cigan", block_wall, tmp_path / "gan", epochs=1), progress=False)
    inv = train(debug_config("inverse", block_wall, tmp_path / "inv", epochs=1), progress=False)
    result = train(debug_config("classifier", block_wall, tmp_path / "clf", epochs=1,
                                cigan_model=gan.run_dir), progress=False)
    assert set(result.final) == {"accuracy", "tpr", "tnr", "tnr_generated", "tpr_clean"}
    f = result.final
    assert f["accuracy"] == pytest.approx(0.5 * f["tpr"] + 0.25 * (f["tnr"] + f["tnr_generated"]))
    prov = json.loads((tmp_path / "clf" / "provenance.json").read_text())
    ckpt = Path(gan.run_dir) / "checkpoints" / "last.pt"
    assert prov["cigan_model"] == gan.run_dir
    assert prov["cigan_checkpoint_sha256"] == file_sha256(ckpt)
    with pytest.raises(TrainError, match="not a CIGAN run"):
        train(debug_config("classifier", block_wall, tmp_path / "clf2",
                           cigan_model=inv.run_dir), progress=False)
    with pytest.raises(ModelError, match="no checkpoint"):
        train(debug_config("classifier", block_wall, tmp_path / "clf3",
                           cigan_model=str(tmp_path / "nothing")), progress=False)


@pytest.mark.parametrize(("domain", "share", "context"),
                         [("rope-static", 0.05, False), ("rope-moving", 0.12, True)])
def test_rope_cigans_default_to_the_thin_rope_reconstruction_share(
        domain: str, share: float, context: bool, tmp_path: Path) -> None:
    data = tmp_path / domain
    record_into(data, f"{domain}-random-poke", episodes=2, steps=2)
    build_index(data)
    run = train(debug_config("cigan", data, tmp_path / "run", epochs=1), progress=False)
    cfg = config_of(run.run_dir)
    assert (cfg.channels, cfg.z_dim, cfg.context, cfg.recon_fg_share) == (1, 0, context, share)
    chosen = train(debug_config("cigan", data, tmp_path / "chosen", epochs=1,
                                net={"recon_fg_share": 0.5}), progress=False)
    assert config_of(chosen.run_dir).recon_fg_share == 0.5  # --set still wins


def test_the_tracker_is_the_inverse_model_on_the_cigans_pairs_with_the_domains_symmetries(
        block_wall: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gan = train(debug_config("cigan", block_wall, tmp_path / "gan", epochs=1), progress=False)
    run = tmp_path / "tracker"
    assert main(vpa_train("tracker", str(block_wall), "--cigan", gan.run_dir, "--out",
                          str(run), "--epochs", "1", "--json")) == 0
    assert json.loads(capsys.readouterr().out)["model"] == "tracker"
    cfg = json.loads((run / "config.json").read_text())
    assert (cfg["model"], cfg["cigan_images"], cfg["symmetries"]) == ("tracker", "both",
                                                                      "domain")
    prov = json.loads((run / "provenance.json").read_text())
    assert prov["symmetries"] == "d4" and prov["cigan_model"] == gan.run_dir  # block-wall
    assert json.loads((run / "model.json").read_text())["name"] == "inverse"
    model: Any = load_model(run)
    assert model.config.head_dims == (2,)  # an inverse model, loaded as any other
    plain = train(debug_config("inverse", block_wall, tmp_path / "inv", epochs=1),
                  progress=False)
    assert json.loads((Path(plain.run_dir) / "provenance.json").read_text())["symmetries"] == (
        "none")
