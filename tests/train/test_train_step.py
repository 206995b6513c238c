"""Each job's ``step`` on one fixed batch: finite logged losses that go down.

The batch and the random draws of the step (fake pairs, perturbations, dropout) are the same
at every step, so what changes is only the weights: an update that does not lower the loss
it optimises is a broken update.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from support.train_kit import debug_config

from vpa.errors import SpecError
from vpa.train.batches import load_train_data
from vpa.train.checkpoint import save
from vpa.train.jobs import Job, make_job

STEPS = 12
# model -> (logged scalar that the step minimises, least relative decrease over STEPS)
TARGETS = {
    "cigan": ("g_q_nll", 0.2),  # -log Q(s|o) of the fakes: Q learns to read the latents
    "inverse": ("loss", 0.01),
    "classifier": ("loss", 0.3),
    "vae": ("loss", 0.01),
}


def run_steps(job: Job, batch: dict[str, torch.Tensor], steps: int = STEPS
              ) -> list[dict[str, float]]:
    opt = job.optimizers()
    logged = []
    for _ in range(steps):
        torch.manual_seed(1)  # dropout: the same mask every step
        logged.append(job.step(batch, opt, 0, torch.Generator().manual_seed(1)))
    return logged


@pytest.mark.parametrize("model", sorted(TARGETS))
def test_losses_finite_and_decreasing(model: str, block_wall: Path, tmp_path: Path) -> None:
    torch.manual_seed(0)
    data = load_train_data(block_wall)
    job = make_job(debug_config(model, block_wall, tmp_path / "run"), data, torch.device("cpu"))
    batch = next(job.batches("train", 0))
    logged = run_steps(job, batch)
    for row in logged:
        bad = {k: v for k, v in row.items() if not np.isfinite(v)}
        assert not bad, bad
    key, least = TARGETS[model]
    first, last = logged[0][key], logged[-1][key]
    assert last < first * (1 - least) if first > 0 else last < first, [r[key] for r in logged]
    if model == "cigan":  # D's own loss falls too, and it tells real from fake by the end
        assert logged[-1]["d_loss"] < 0.8 * logged[0]["d_loss"]
        assert logged[-1]["d_p_real"] > logged[-1]["d_p_fake"]
        assert logged[0]["g_info_weight"] == pytest.approx(0.01)


def test_c3igan_step_on_varying_walls(walls: Path, tmp_path: Path) -> None:
    """Walls placed anew per episode: the job turns context on and the step learns."""
    torch.manual_seed(0)
    data = load_train_data(walls)
    assert data.context_varies
    job = make_job(debug_config("cigan", walls, tmp_path / "run"), data, torch.device("cpu"))
    model: Any = job.model
    assert model.config.context
    batch = next(job.batches("train", 0))
    assert batch["context"].shape == batch["obs"].shape
    vae = make_job(debug_config("vae", walls, tmp_path / "vae"), data, torch.device("cpu"))
    assert "context" not in next(vae.batches("train", 0))  # only gathered when read
    logged = run_steps(job, batch)
    assert all(np.isfinite(v) for row in logged for v in row.values())
    assert logged[-1]["g_q_nll"] < 0.8 * logged[0]["g_q_nll"]


def test_inverse_two_block_learns_the_choice(two_block: Path, tmp_path: Path) -> None:
    torch.manual_seed(0)
    data = load_train_data(two_block)
    job = make_job(debug_config("inverse", two_block, tmp_path / "run"), data,
                   torch.device("cpu"))
    cfg: Any = job.model.config
    assert (cfg.n_choices, cfg.head_dims) == (2, (2,))
    assert cfg.action_high == pytest.approx((0.15, 0.15))  # the domain's bound, not the data's
    batch = next(job.batches("train", 0))
    assert set(batch["action_choice"].tolist()) <= {0, 1}
    logged = run_steps(job, batch, 20)
    assert logged[-1]["ce"] < 0.99 * logged[0]["ce"]


def saved_cigan(block_wall: Path, run: Path, data: Any) -> None:
    """An untrained debug CIGAN saved as a run's last checkpoint (for --cigan)."""
    cigan = make_job(debug_config("cigan", block_wall, run), data, torch.device("cpu"))
    save(run / "checkpoints" / "last.pt", model_name="cigan", model=cigan.model,
         optimizers={}, epoch=0, step=0)


def test_classifier_with_generated_negatives(block_wall: Path, tmp_path: Path) -> None:
    torch.manual_seed(0)
    data = load_train_data(block_wall)
    saved_cigan(block_wall, tmp_path / "g", data)
    cfg = debug_config("classifier", block_wall, tmp_path / "c", cigan_model=str(tmp_path / "g"))
    job: Any = make_job(cfg, data, torch.device("cpu"))
    batch = next(job.batches("train", 0))
    with_fakes = job._with_generated(batch, torch.Generator().manual_seed(0))
    assert with_fakes["gen_obs"].shape == batch["obs"].shape
    assert not torch.equal(with_fakes["gen_obs"], batch["obs"])
    logged = run_steps(job, batch)
    assert logged[-1]["loss"] < 0.7 * logged[0]["loss"]


def test_inverse_with_imagined_targets(block_wall: Path, tmp_path: Path) -> None:
    torch.manual_seed(0)
    data = load_train_data(block_wall)
    saved_cigan(block_wall, tmp_path / "g", data)
    plain: Any = make_job(debug_config("inverse", block_wall, tmp_path / "p"), data,
                          torch.device("cpu"))
    cfg = debug_config("inverse", block_wall, tmp_path / "i", cigan_model=str(tmp_path / "g"))
    job: Any = make_job(cfg, data, torch.device("cpu"))
    batch = next(job.batches("train", 0))
    assert plain._with_imagined_targets(batch, torch.Generator()) is batch
    mixed = job._with_imagined_targets(batch, torch.Generator().manual_seed(0))
    same = (mixed["next_obs"] == batch["next_obs"]).flatten(1).all(1)  # (B,)
    assert 0 < int((~same).sum()) < len(same)  # about half the targets are imagined
    assert torch.equal(mixed["obs"], batch["obs"])  # the current observation stays real
    assert torch.equal(mixed["action"], batch["action"])
    logged = run_steps(job, batch)
    assert logged[-1]["loss"] < logged[0]["loss"]
    assert job.provenance()["cigan_model"] == str(tmp_path / "g")


def test_inverse_with_both_images_imagined(block_wall: Path, tmp_path: Path) -> None:
    from vpa.models.cigan import CIGAN
    from vpa.train.checkpoint import load_model

    torch.manual_seed(0)
    data = load_train_data(block_wall)
    saved_cigan(block_wall, tmp_path / "g", data)
    target: Any = make_job(debug_config("inverse", block_wall, tmp_path / "t",
                                        cigan_model=str(tmp_path / "g")), data,
                           torch.device("cpu"))
    job: Any = make_job(debug_config("inverse", block_wall, tmp_path / "i",
                                     cigan_model=str(tmp_path / "g"), cigan_images="both"),
                        data, torch.device("cpu"))
    batch = next(job.batches("train", 0))
    mixed = job._with_imagined_targets(batch, torch.Generator().manual_seed(0))
    obs_same = (mixed["obs"] == batch["obs"]).flatten(1).all(1)
    tgt_same = (mixed["next_obs"] == batch["next_obs"]).flatten(1).all(1)
    assert torch.equal(obs_same, tgt_same) and 0 < int((~obs_same).sum()) < len(obs_same)
    # the same rows and the same targets as "target" mode (one z per row, drawn alike) ...
    only = target._with_imagined_targets(batch, torch.Generator().manual_seed(0))
    assert torch.equal(only["next_obs"], mixed["next_obs"])
    # ... and the observation is G's first image of (Q(o), Q(o)) with that row's z
    g = load_model(str(tmp_path / "g"))
    assert isinstance(g, CIGAN)
    z = torch.randn(len(obs_same), g.config.z_dim, generator=torch.Generator().manual_seed(0))
    s = g.eval().encode_q(batch["obs"])
    want, _ = g.generate(s, s, z)
    row = int((~obs_same).nonzero()[0])
    torch.testing.assert_close(mixed["obs"][row], want[row], atol=1e-5, rtol=1e-5)
    logged = run_steps(job, batch)
    assert logged[-1]["loss"] < logged[0]["loss"]
    # held out: the real pairs, and the same pairs as the CIGAN draws them
    got = job.evaluate(0, torch.Generator())
    assert {"action_rmse", "imagined_action_rmse"} <= set(got)
    assert got["imagined_action_rmse"] != got["action_rmse"]
    assert job.evaluate(0, torch.Generator()) == got  # its own draws: repeatable
    plain: Any = make_job(debug_config("inverse", block_wall, tmp_path / "p"), data,
                          torch.device("cpu"))
    assert not any(k.startswith("imagined_") for k in plain.evaluate(0, torch.Generator()))
    with pytest.raises(SpecError, match="cigan_images 'obs'"):
        debug_config("inverse", block_wall, tmp_path / "x", cigan_images="obs")
    with pytest.raises(SpecError, match="is for the inverse model with a CIGAN run"):
        debug_config("inverse", block_wall, tmp_path / "x", cigan_images="both")
    with pytest.raises(SpecError, match="is for the inverse model with a CIGAN run"):
        debug_config("classifier", block_wall, tmp_path / "x", cigan_images="both",
                     cigan_model=str(tmp_path / "g"))


def test_classifier_random_negatives_are_perturbed_like_positives(block_wall: Path,
                                                                  tmp_path: Path) -> None:
    """The perturbation must not give the label away (it did: "noisy = feasible")."""
    from vpa.models.classifier import make_training_pairs

    data = load_train_data(block_wall)
    job = make_job(debug_config("classifier", block_wall, tmp_path / "c"), data,
                   torch.device("cpu"))
    batch = next(job.batches("train", 0))
    o, o2 = batch["obs"], batch["next_obs"]
    cfg: Any = job.model.config
    x, _, labels = make_training_pairs(o, o2, cfg, generator=torch.Generator().manual_seed(0))

    def roughness(images: torch.Tensor) -> float:  # pixel noise: mean |horizontal gradient|
        return float((images[..., 1:] - images[..., :-1]).abs().mean())

    pos, neg = x[labels > 0.5], x[labels < 0.5]
    assert cfg.noise_std > 0 and roughness(pos) > 2 * roughness(o)
    assert roughness(neg) == pytest.approx(roughness(pos), rel=0.2)
