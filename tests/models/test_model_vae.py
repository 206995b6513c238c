"""Convolutional VAE: shapes, ELBO terms, beta, training, I/O."""

from __future__ import annotations

import io

import pytest
import torch

from vpa.errors import ModelError
from vpa.models.vae import VAE, VAEConfig, losses

B = 8


def make(**overrides: object) -> VAE:
    torch.manual_seed(0)
    return VAE(VAEConfig.preset("debug", **overrides))


def images(seed: int, c: int = 3) -> torch.Tensor:
    return torch.rand(B, c, 64, 64, generator=torch.Generator().manual_seed(seed)) * 2 - 1


@pytest.mark.parametrize("channels", [1, 3])
def test_shapes(channels: int) -> None:
    model = make(channels=channels)
    o = images(1, channels)
    out = model(o)
    assert out.recon.shape == o.shape
    assert out.mean.shape == out.log_var.shape == (B, 4)
    assert model.embed(o).shape == (B, 4)
    decoded = model.decode(torch.randn(B, 4))
    assert decoded.shape == o.shape and decoded.abs().max() <= 1
    with pytest.raises(ModelError, match=r"vae.decode\(e\): expected shape \(B, 4\)"):
        model.decode(torch.randn(B, 5))


def test_embedding_is_deterministic_in_eval() -> None:
    model = make().eval()
    o = images(1)
    assert torch.equal(model.embed(o), model.embed(o))
    assert not torch.equal(model(o).recon, model(o).recon)  # the sample is random


def test_loss_terms_and_beta() -> None:
    model = make(beta=0.0)
    batch = {"obs": images(1)}
    out = losses(model, batch, generator=torch.Generator().manual_seed(0))
    assert all(bool(torch.isfinite(v)) for v in out.values())
    assert out["kl"] >= 0
    assert torch.allclose(out["loss"], out["recon"])
    heavy = VAE(VAEConfig.preset("debug", beta=4.0))
    heavy.load_state_dict(model.state_dict())
    out4 = losses(heavy, batch, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(out4["loss"], out4["recon"] + 4.0 * out4["kl"])


def squares(seed: int) -> torch.Tensor:
    # Block-like scenes: a bright 12x12 square on a dark table, at a random place.
    g = torch.Generator().manual_seed(seed)
    out = -torch.ones(B, 3, 64, 64)
    for i, (y, x) in enumerate(torch.randint(0, 52, (B, 2), generator=g).tolist()):
        out[i, :, y : y + 12, x : x + 12] = 1.0
    return out


def test_loss_decreases() -> None:
    model = make()
    batch = {"obs": squares(1)}
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    seen = []
    for _ in range(30):
        out = losses(model, batch, generator=torch.Generator().manual_seed(0))
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        seen.append(out["loss"].item())
    assert seen[-1] < 0.8 * seen[0]


def test_state_dict_round_trip_gives_identical_outputs() -> None:
    model = make()
    losses(model, {"obs": images(1)})  # move BatchNorm running stats off their defaults
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    buf.seek(0)
    fresh = VAE(VAEConfig.from_dict(model.config.to_dict()))
    fresh.load_state_dict(torch.load(buf, weights_only=True))
    o = images(2)
    assert torch.equal(model.eval().embed(o), fresh.eval().embed(o))
    e = torch.randn(B, 4)
    assert torch.equal(model.decode(e), fresh.decode(e))
