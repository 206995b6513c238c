"""Encoding through G: batched restarts, started from Q(s|o), with a reconstruction error."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from support.plan_kit import Kit, scene_images

from vpa.errors import PlanError, SpecError
from vpa.images import to_uint8
from vpa.models.registry import make_model
from vpa.plan.encode import EncodeConfig, encode


def test_encoding_never_does_worse_than_the_posterior(kit: Kit) -> None:
    g = kit.load_cigan()
    start, goal, _, _, _ = scene_images(1)
    encs = encode(g, np.stack([start, goal]), config=EncodeConfig(restarts=4, steps=5))
    assert len(encs) == 2
    for e in encs:
        assert e.latent.shape == (g.config.s_dim,) and e.noise.shape == (g.config.z_dim,)
        assert 0.0 <= e.error <= e.q_error + 1e-6  # restart 0 starts at Q's mean, best kept
        assert e.image.shape == (64, 64, 3) and e.image.dtype == np.uint8
        assert np.isfinite(e.latent).all()


def test_optimisation_recovers_a_known_latent() -> None:
    # A random generator, its weights scaled up so that images depend on s; the target is
    # its own image of a known s*. From prior starts, 50 Adam steps find s* again.
    torch.manual_seed(0)
    g = make_model("cigan", "debug").eval()
    with torch.no_grad():
        for m in g.generator.modules():
            if isinstance(m, torch.nn.ConvTranspose2d):
                m.weight.mul_(15.0)
        s_true, z_true = torch.randn(1, 4), torch.randn(1, 2)
        target = to_uint8(g.generate(s_true, s_true, z_true)[0])[0]

    def run(steps: int) -> float:
        cfg = EncodeConfig(restarts=2, steps=steps, init="prior", lr=0.1)
        enc = encode(g, target, config=cfg, generator=torch.Generator().manual_seed(0))[0]
        return float(np.linalg.norm(enc.latent - s_true[0].numpy()))

    assert run(0) > 1.0
    assert run(50) < 0.2


def test_context_must_match_the_model() -> None:
    plain = make_model("cigan", "debug").eval()
    c3 = make_model("cigan", "debug", context=True).eval()
    img = np.zeros((64, 64, 3), np.uint8)
    with pytest.raises(PlanError, match="needs no context image"):
        encode(plain, img, context=img)
    with pytest.raises(PlanError, match="needs a context image"):
        encode(c3, img)
    assert len(encode(c3, img, context=img, config=EncodeConfig(restarts=2, steps=1))) == 1


def test_bad_encode_config_is_refused() -> None:
    g = make_model("cigan", "debug").eval()
    with pytest.raises(SpecError, match=r"^encode config: init 'zero' is not one of q, prior$"):
        encode(g, np.zeros((64, 64, 3), np.uint8), config=EncodeConfig(init="zero"))


def test_a_model_with_a_scene_weighs_object_pixels_like_scene_pixels() -> None:
    # A recon-trained model keeps a scene image; encoding then scores the reconstruction by
    # foreground_l1 against it, so its error is the balanced one, not the plain pixel mean.
    torch.manual_seed(0)
    g = make_model("cigan", "debug", recon_weight=1.0).eval()
    target = np.full((64, 64, 3), 128, np.uint8)
    target[10:14, 20:24] = (40, 200, 40)  # a small block on a grey table
    with torch.no_grad():
        g.get_buffer("scene").fill_(128 / 127.5 - 1.0)
        g.get_buffer("scene_updates").fill_(1)
    cfg = EncodeConfig(restarts=1, steps=0)
    balanced = encode(g, target, config=cfg)[0]
    with torch.no_grad():
        g.get_buffer("scene").fill_(5.0)  # nothing matches it: every pixel is "object"
    plain = encode(g, target, config=cfg)[0]
    with torch.no_grad():
        recon = torch.as_tensor(balanced.image, dtype=torch.float32)
        err = (recon - torch.as_tensor(target, dtype=torch.float32)).abs().sum(-1) / 255 / 3
        fg = torch.zeros(64, 64, dtype=torch.bool)
        fg[10:14, 20:24] = True
    # error is in [0, 1] intensity; uint8 rounding of the image allows ~1/255 slack
    assert plain.error == pytest.approx(float(err.mean()), abs=3e-3)
    assert balanced.error == pytest.approx(float(err[fg].mean() + err[~fg].mean()) / 2, abs=3e-3)
    assert balanced.error > 2 * plain.error  # the block's pixels are the worst reproduced
