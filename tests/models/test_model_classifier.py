"""Transition classifier: shapes, positive/negative construction, loss, training, I/O."""

from __future__ import annotations

import io

import pytest
import torch

from vpa.errors import ModelError
from vpa.models.classifier import (
    ClassifierConfig,
    TransitionClassifier,
    losses,
    make_training_pairs,
    perturb_pairs,
    shift_images,
    shuffled_pairs,
)

B = 8


def make(**overrides: object) -> TransitionClassifier:
    torch.manual_seed(0)
    return TransitionClassifier(ClassifierConfig.preset("debug", **overrides))


def images(seed: int, n: int = B, c: int = 3) -> torch.Tensor:
    return torch.rand(n, c, 64, 64, generator=torch.Generator().manual_seed(seed)) * 2 - 1


def test_shapes_and_probabilities() -> None:
    model = make()
    logits = model(images(1), images(2))
    p = model.prob(images(1), images(2))
    assert logits.shape == p.shape == (B,)
    assert bool(((p > 0) & (p < 1)).all())
    rope = make(channels=1)
    assert rope(images(1, c=1), images(2, c=1)).shape == (B,)


def test_shift_moves_a_pixel() -> None:
    x = -torch.ones(2, 1, 64, 64)
    x[:, 0, 10, 20] = 1.0
    out = shift_images(x, torch.tensor([2, -3]), torch.tensor([1, 0]))
    assert out[0, 0, 12, 21] == 1.0 and out[1, 0, 7, 20] == 1.0
    assert int((out == 1.0).sum()) == 2


def test_perturbation_is_small_and_switchable() -> None:
    o, o2 = images(1), images(2)
    same = perturb_pairs(o, o2, max_shift_px=0, noise_std=0.0)
    assert torch.equal(same[0], o) and torch.equal(same[1], o2)
    noisy = perturb_pairs(o, o2, max_shift_px=0, noise_std=0.05)
    assert 0.0 < float((noisy[0] - o).abs().mean()) < 0.1
    flat = torch.linspace(-1, 1, 64).view(1, 1, 1, 64).expand(B, 1, 64, 64)
    shifted = perturb_pairs(flat, flat, max_shift_px=2, noise_std=0.0)
    step = 2 / 63
    assert float((shifted[0] - flat).abs().max()) <= 2 * step + 1e-6
    assert torch.equal(shifted[0], shifted[1])  # one shift per pair, not per image


def test_shuffled_pairs_break_every_true_pair() -> None:
    ids = torch.arange(B, dtype=torch.float32).view(B, 1, 1, 1).expand(B, 1, 64, 64)
    for seed in range(5):
        a, b = shuffled_pairs(ids, ids, torch.Generator().manual_seed(seed))
        assert bool((a[:, 0, 0, 0] != b[:, 0, 0, 0]).all())
        assert sorted(a[:, 0, 0, 0].tolist()) == list(range(B))
    with pytest.raises(ModelError, match="at least 2 pairs, got 1"):
        shuffled_pairs(ids[:1], ids[:1])


def test_training_pairs_count_and_labels() -> None:
    cfg = ClassifierConfig.preset("debug")
    o, o2, labels = make_training_pairs(images(1), images(2), cfg, gen_o=images(3, 5),
                                        gen_o2=images(4, 5))  # fmt: skip
    assert o.shape == o2.shape == (2 * B + 5, 3, 64, 64)
    assert labels.tolist() == [1.0] * B + [0.0] * (B + 5)
    assert torch.equal(o[-5:], images(3, 5))
    with pytest.raises(ModelError, match="give both gen_o and gen_o2"):
        make_training_pairs(images(1), images(2), cfg, gen_o=images(3))


def test_loss_finite_and_decreases_with_generated_negatives() -> None:
    model = make()
    batch = {"obs": images(1), "next_obs": images(2), "gen_obs": images(3, 4),
             "gen_next_obs": images(4, 4)}  # fmt: skip
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    seen = []
    for _ in range(30):
        out = losses(model, batch, generator=torch.Generator().manual_seed(0))
        assert all(bool(torch.isfinite(v)) for v in out.values())
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        seen.append(out["loss"].item())
    assert seen[-1] < 0.5 * seen[0]
    assert out["p_pos"] > out["p_neg"]


def test_state_dict_round_trip_gives_identical_outputs() -> None:
    model = make()
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    buf.seek(0)
    fresh = TransitionClassifier(ClassifierConfig.from_dict(model.config.to_dict()))
    fresh.load_state_dict(torch.load(buf, weights_only=True))
    o, o2 = images(1), images(2)
    assert torch.equal(model.eval()(o, o2), fresh.eval()(o, o2))
