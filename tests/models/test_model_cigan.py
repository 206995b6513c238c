"""Causal InfoGAN / C3IGAN: shapes, compositing, schedules, switches, losses, training, I/O."""

from __future__ import annotations

import io
import json

import pytest
import torch
from torch.nn.utils import parametrize

from vpa.errors import ModelError, SpecError
from vpa.models.cigan import (
    CIGAN,
    CIGANConfig,
    composite,
    d_loss,
    g_loss,
    info_weight,
    instance_noise_std,
    recalibrate_batchnorm,
    reconstruction_l1,
)

B = 6
MODES = {
    "blocks": {"channels": 3, "z_dim": 2},
    "rope_no_z": {"channels": 1, "z_dim": 0},
    "c3igan": {"channels": 1, "z_dim": 0, "context": True},
    "c3igan_rgb_z": {"channels": 3, "z_dim": 2, "context": True},
}


def make(**overrides: object) -> CIGAN:
    torch.manual_seed(0)
    return CIGAN(CIGANConfig.preset("debug", **overrides))


def images(c: int, seed: int, n: int = B) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, c, 64, 64, generator=g) * 2 - 1


def batch_for(model: CIGAN) -> dict[str, torch.Tensor]:
    c = model.config.channels
    batch = {"obs": images(c, 1), "next_obs": images(c, 2)}
    if model.config.context:
        batch["context"] = images(c, 3)
    return batch


@pytest.mark.parametrize("mode", sorted(MODES))
def test_shapes_every_mode(mode: str) -> None:
    model = make(**MODES[mode])
    cfg = model.config
    s = model.sample_prior(B)
    s2 = model.sample_next(s, 5)
    assert s.shape == (B, cfg.s_dim)
    assert s2.shape == (B, 5, cfg.s_dim)
    context = images(cfg.channels, 3) if cfg.context else None
    o, o2 = model.generate(s, s2[:, 0], context=context)
    assert o.shape == o2.shape == (B, cfg.channels, 64, 64)
    assert o.min() >= -1 and o.max() <= 1
    assert model.encode_q(o).shape == (B, cfg.s_dim)
    assert model.discriminate(o, o2).shape == (B,)


def test_z_dim_zero_drops_noise() -> None:
    model = make(channels=1, z_dim=0).eval()
    s = model.sample_prior(B)
    first = model.generate(s, s)[0]
    again = model.generate(s, s)[0]  # no noise: the same latents give the same images
    assert torch.equal(first, again)
    assert model.generator.net[0].in_channels == 2 * model.config.s_dim
    with pytest.raises(ModelError, match=r"generate\(z\)"):
        model.generate(s, s, z=torch.zeros(B, 3))


def test_noise_changes_images_when_z_dim_positive() -> None:
    model = make(channels=3, z_dim=2).eval()
    s = model.sample_prior(B)
    assert not torch.equal(model.generate(s, s)[0], model.generate(s, s)[0])


def test_context_is_composited_onto_the_obstacles() -> None:
    model = make(**MODES["c3igan"]).eval()
    s = model.sample_prior(B)
    context = images(1, 5)
    o, o2 = model.generate(s, s, context=context)
    # Adding non-negative intensity can only brighten the obstacles image.
    assert bool((o >= context - 1e-6).all()) and bool((o2 >= context - 1e-6).all())
    white = torch.ones(B, 1, 64, 64)
    assert torch.equal(model.generate(s, s, context=white)[0], white)
    raw = model.generator(s, s, torch.zeros(B, 0), context)
    assert torch.allclose(torch.cat([o, o2], 1), composite(raw, context))


def test_context_required_iff_configured() -> None:
    s = torch.zeros(2, 4)
    with pytest.raises(ModelError, match="needs a context image"):
        make(context=True).generate(s, s)
    with pytest.raises(ModelError, match="takes no context"):
        make().generate(s, s, context=images(3, 0, 2))


def test_wrong_image_shape_is_refused() -> None:
    with pytest.raises(ModelError, match=r"expected shape \(B, 3, 64, 64\), got \(2, 1, 64, 64\)"):
        make().encode_q(torch.zeros(2, 1, 64, 64))


def test_info_weight_schedule() -> None:
    cfg = CIGANConfig.preset("debug")
    got = [info_weight(cfg, e) for e in (0, 4, 5, 9, 10, 44, 45, 200)]
    assert got == [0.01, 0.01, 0.02, 0.02, 0.03, 0.09, 0.1, 0.1]
    assert CIGAN(cfg).info_weight(12) == 0.03
    capped = CIGANConfig.preset("debug", info_weight_max=0.05)
    assert info_weight(capped, 100) == 0.05


def test_instance_noise_anneals_and_switches_off() -> None:
    cfg = CIGANConfig.preset("debug", instance_noise_start=0.2, instance_noise_anneal_epochs=10)
    assert [instance_noise_std(cfg, e) for e in (0, 5, 10, 20)] == [0.2, 0.1, 0.0, 0.0]
    off = CIGANConfig.preset("debug", instance_noise=False)
    assert instance_noise_std(off, 0) == 0.0


@pytest.mark.parametrize("on", [True, False])
def test_spectral_norm_switch(on: bool) -> None:
    model = make(spectral_norm=on)
    convs = [m for m in model.discriminator.modules() if isinstance(m, torch.nn.Conv2d)]
    assert len(convs) == 5
    assert all(parametrize.is_parametrized(m, "weight") == on for m in convs)
    keys = model.discriminator.state_dict().keys()
    assert any("parametrizations" in k for k in keys) == on
    others = [model.generator, model.posterior]  # only D is normalised
    assert not any(parametrize.is_parametrized(m) for o in others for m in o.modules())


def test_label_smoothing_switch_changes_only_the_real_term() -> None:
    values = {}
    for smooth in (True, False):
        model = make(label_smoothing=smooth, instance_noise=False)
        values[smooth] = d_loss(model, batch_for(model), generator=torch.Generator().manual_seed(0))
    assert not torch.allclose(values[True]["d_real"], values[False]["d_real"])
    assert torch.allclose(values[True]["d_fake"], values[False]["d_fake"])


@pytest.mark.parametrize("mode", sorted(MODES))
def test_losses_are_finite(mode: str) -> None:
    model = make(**MODES[mode])
    batch = batch_for(model)
    for out in (d_loss(model, batch, epoch=3), g_loss(model, batch, epoch=3)):
        assert all(bool(torch.isfinite(v).all()) for v in out.values()), out
    assert g_loss(model, batch, epoch=12)["info_weight"].item() == pytest.approx(0.03)


def test_g_loss_leaves_no_gradient_on_d() -> None:
    model = make()
    g_loss(model, batch_for(model))["loss"].backward()
    assert all(p.grad is None for p in model.discriminator_parameters())
    assert all(p.requires_grad for p in model.discriminator_parameters())
    assert any(p.grad is not None for p in model.posterior.parameters())
    assert any(p.grad is not None for p in model.transition.parameters())


def test_missing_batch_key_is_named() -> None:
    model = make(context=True)
    with pytest.raises(ModelError, match=r"d_loss: batch lacks \['context'\]"):
        d_loss(model, {"obs": images(3, 0), "next_obs": images(3, 1)})


def test_info_and_transition_losses_decrease() -> None:
    model = make(**MODES["c3igan_rgb_z"])
    batch = batch_for(model)
    opt = torch.optim.Adam(model.generator_parameters(), lr=2e-3)

    def step(train: bool) -> dict[str, torch.Tensor]:
        out = g_loss(model, batch, epoch=40, generator=torch.Generator().manual_seed(7))
        if train:
            opt.zero_grad()
            out["loss"].backward()
            opt.step()
        return out

    before = step(False)
    for _ in range(30):
        step(True)
    after = step(False)
    assert after["q_nll"] < before["q_nll"] - 1.0
    assert after["transition"] < before["transition"]


def test_recon_term_is_off_by_default_and_added_when_weighted() -> None:
    batch = batch_for(make())
    gen = torch.Generator
    plain = g_loss(make(), batch, generator=gen().manual_seed(1))
    assert "recon" not in plain
    weighted = g_loss(make(recon_weight=2.0), batch, generator=gen().manual_seed(1))
    # Same seed and weights: the GAN, info and transition terms are the same draws.
    rest = weighted["loss"] - 2.0 * weighted["recon"]
    assert rest.item() == pytest.approx(plain["loss"].item(), rel=1e-5)
    assert weighted["recon"].item() > 0
    with pytest.raises(ModelError, match="next_obs"):
        g_loss(make(recon_weight=1.0), {"obs": batch["obs"]})


def scene_with_blocks(n: int, seed: int) -> torch.Tensor:
    """A grey scene with one bright 4x4 block at a random place per image: (n, 3, 64, 64)."""
    g = torch.Generator().manual_seed(seed)
    out = torch.full((n, 3, 64, 64), -0.2)
    for i, (y, x) in enumerate(torch.randint(0, 60, (n, 2), generator=g).tolist()):
        out[i, :, y:y + 4, x:x + 4] = 0.9
    return out


@pytest.mark.parametrize("balance", [True, False])
def test_reconstruction_weighs_the_moving_object(
    balance: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    model = make(recon_balance=balance)
    batch = {"obs": scene_with_blocks(B, 0), "next_obs": scene_with_blocks(B, 1)}
    empty = torch.full((B, 3, 64, 64), -0.2)  # the scene right, the blocks missing
    monkeypatch.setattr(model, "generate", lambda *a, **k: (empty, empty))
    loss = reconstruction_l1(model, batch).item()
    # Per channel, each block pixel is 1.1 off. Balanced, the foreground's half carries it
    # (the background is exact); as a plain mean, 16 of 4,096 pixels do.
    expected = 1.1 / 2 if balance else 1.1 * 16 / 4096
    assert loss == pytest.approx(expected, rel=1e-4)


@pytest.mark.parametrize("share", [0.5, 0.1, 0.25])
def test_reconstruction_foreground_share(share: float, monkeypatch: pytest.MonkeyPatch) -> None:
    model = make(recon_fg_share=share)
    batch = {"obs": scene_with_blocks(B, 0), "next_obs": scene_with_blocks(B, 1)}
    painted = torch.full((B, 3, 64, 64), 0.9)  # every block pixel right, the scene all wrong
    monkeypatch.setattr(model, "generate", lambda *a, **k: (painted, painted))
    # per channel the background is 1.1 off and the blocks exact: the background's weight
    assert reconstruction_l1(model, batch).item() == pytest.approx(1.1 * (1 - share), rel=1e-4)
    with pytest.raises(SpecError, match=r"cigan config: recon_fg_share must be < 1, got 1.0"):
        make(recon_fg_share=1.0)


def test_running_scene_only_with_balanced_reconstruction() -> None:
    assert make().scene_image() is None  # the paper's CIGAN: state_dict keys unchanged
    assert "scene" not in make().state_dict()
    assert make(recon_weight=1.0, recon_balance=False).scene_image() is None
    model = make(recon_weight=1.0)
    batch = {"obs": scene_with_blocks(B, 0), "next_obs": scene_with_blocks(B, 1)}
    model.eval()
    reconstruction_l1(model, batch)
    assert float(model.get_buffer("scene_updates")) == 0  # eval mode leaves it alone
    model.train()
    reconstruction_l1(model, batch)
    scene = model.scene_image()
    assert scene is not None and torch.allclose(scene, torch.full_like(scene, -0.2))
    bright = {k: torch.full_like(v, 0.8) for k, v in batch.items()}
    reconstruction_l1(model, bright)  # moves 1% of the way: -0.2 + 0.01 * 1.0
    assert float(scene.mean()) == pytest.approx(-0.19, abs=1e-5)
    assert float(model.get_buffer("scene_updates")) == 2
    assert "scene" in model.state_dict()


def test_interp_fraction_starts_that_share_of_fakes_between_real_encodings() -> None:
    from vpa.models.cigan import _imagine

    model = make(interp_fraction=0.5).eval()
    real = scene_with_blocks(8, 0)
    with torch.no_grad():
        _, _, s, _ = _imagine(model, 8, None, torch.Generator().manual_seed(0), real)
        mean = model.posterior(real)[0]  # (8, S)
    # Rows 0..3 lie on segments between two of the real frames' encodings: within their
    # bounding box, and (debug preset, S = 4) far from the prior's typical norm of 2.
    low, high = mean.min(0).values, mean.max(0).values
    assert bool(((s[:4] >= low - 1e-6) & (s[:4] <= high + 1e-6)).all())
    assert not bool(((s[4:] >= low) & (s[4:] <= high)).all())  # prior draws
    off = make().eval()
    with torch.no_grad():
        _, _, s_off, _ = _imagine(off, 8, None, torch.Generator().manual_seed(0), real)
        prior = off.sample_prior(8, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(s_off, prior)  # 0: every row from the prior, as before
    out = g_loss(make(interp_fraction=0.5), batch_for(make()))
    assert torch.isfinite(out["loss"])
    with pytest.raises(SpecError, match=r"interp_fraction must be <= 1, got 1\.5"):
        CIGANConfig.preset("debug", interp_fraction=1.5)


def test_recon_term_trains_g_and_q_to_reproduce_real_pairs() -> None:
    model = make(recon_weight=1.0, recon_balance=False)
    batch = {"obs": scene_with_blocks(B, 0), "next_obs": scene_with_blocks(B, 1)}
    opt = torch.optim.Adam(model.generator_parameters(), lr=2e-3)
    before = reconstruction_l1(model, batch, torch.Generator().manual_seed(0)).item()
    for _ in range(40):
        loss = reconstruction_l1(model, batch, torch.Generator().manual_seed(0))
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.5 * before


def test_d_loss_decreases_on_a_fixed_batch() -> None:
    model = make()
    batch = batch_for(model)
    opt = torch.optim.Adam(model.discriminator_parameters(), lr=2e-3)
    losses = []
    for _ in range(30):
        out = d_loss(model, batch, generator=torch.Generator().manual_seed(3))
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        losses.append(out["loss"].item())
    assert losses[-1] < 0.8 * losses[0]


def test_state_dict_round_trip_gives_identical_outputs() -> None:
    model = make(**MODES["c3igan_rgb_z"])
    g_loss(model, batch_for(model))["loss"].backward()  # touch spectral-norm buffers too
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    buf.seek(0)
    saved = json.loads(json.dumps(model.config.to_dict()))
    fresh = CIGAN(CIGANConfig.from_dict(saved))
    fresh.load_state_dict(torch.load(buf, weights_only=True))
    model.eval()
    fresh.eval()
    s, z, ctx = torch.randn(B, 4), torch.randn(B, 2), images(3, 9)
    for a, b in zip(model.generate(s, s, z, ctx), fresh.generate(s, s, z, ctx), strict=True):
        assert torch.equal(a, b)
    o = images(3, 4)
    assert torch.equal(model.discriminate(o, o), fresh.discriminate(o, o))
    assert torch.equal(model.encode_q(o), fresh.encode_q(o))
    rngs = [torch.Generator().manual_seed(1) for _ in range(2)]
    assert torch.equal(
        model.sample_next(s, 3, generator=rngs[0]), fresh.sample_next(s, 3, generator=rngs[1])
    )


def test_config_validation_reports_every_problem() -> None:
    with pytest.raises(SpecError, match=r"s_dim must be >= 1, got 0; z_dim must be >= 0, got -1"):
        CIGANConfig.preset("debug", s_dim=0, z_dim=-1)


@pytest.mark.parametrize("bad", [-1.0, float("nan")])
def test_a_negative_or_nan_loss_weight_is_refused(bad: float) -> None:
    with pytest.raises(SpecError, match=r"recon_weight must be (>= 0|a finite number)"):
        CIGANConfig.preset("debug", recon_weight=bad)


@pytest.mark.parametrize("mode", ["blocks", "c3igan"])
def test_recalibrated_eval_mode_matches_the_batch_statistics_of_real_data(mode: str) -> None:
    model = make(**MODES[mode])
    batch = batch_for(model)
    bns = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d | torch.nn.BatchNorm1d)]
    assert bns
    with torch.no_grad():
        for m in bns:  # statistics from somewhere else entirely, as after training on priors
            m.running_mean.fill_(5.0)
            m.running_var.fill_(9.0)
        model.train()  # Q with batch statistics, G on Q's batch-statistics means
        obs = torch.cat([batch["obs"], batch["next_obs"]])
        q_batch = model.posterior(obs)[0]
        model.eval()
        q_stale = model.encode_q(obs)
    scale = float(q_batch.abs().max())
    assert not torch.allclose(q_stale, q_batch, atol=0.5 * scale)
    pairs = recalibrate_batchnorm(model, [batch])
    assert pairs == B and not model.training
    assert all(m.momentum == 0.1 for m in bns)  # restored
    with torch.no_grad():
        q_eval = model.encode_q(obs)
    # cumulative statistics of one batch are that batch's (up to the unbiased variance,
    # n/(n-1) with n = 12 rows where a layer has 1×1 maps)
    assert torch.allclose(q_eval, q_batch, atol=0.1 * scale)


def test_recalibration_leaves_the_weights_and_d_alone_and_names_a_missing_key() -> None:
    model = make()
    batch = batch_for(model)
    weights = {k: v.clone() for k, v in model.state_dict().items()
               if "running" not in k and "num_batches" not in k}
    recalibrate_batchnorm(model, [batch, batch])
    after = model.state_dict()
    assert all(torch.equal(v, after[k]) for k, v in weights.items())
    with pytest.raises(ModelError, match="next_obs"):
        recalibrate_batchnorm(model, [{"obs": batch["obs"]}])
