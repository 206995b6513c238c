"""Inverse model: per-domain heads, bounded outputs, the paper's head widths, loss, I/O."""

from __future__ import annotations

import io
import json

import pytest
import torch
from support.train_kit import DOMAIN_HEADS

from vpa.errors import ModelError, SpecError
from vpa.models.inverse import ActionHead, InverseConfig, InverseModel, losses

B = 8
RANGES = {
    "rope": ((0.0, -2.0, 0.5, -1.0), (1.0, 2.0, 1.5, 3.0)),
    "block_wall": ((-0.05, -0.05), (0.05, 0.05)),
    "two_block": ((-0.1, -0.2), (0.1, 0.2)),
}


def make(domain: str, **overrides: object) -> InverseModel:
    torch.manual_seed(0)
    low, high = RANGES[domain]
    fields = {**DOMAIN_HEADS[domain], "action_low": low, "action_high": high, **overrides}
    return InverseModel(InverseConfig.preset("debug", **fields))


def images(c: int, seed: int) -> torch.Tensor:
    return torch.rand(B, c, 64, 64, generator=torch.Generator().manual_seed(seed)) * 2 - 1


def batch_for(model: InverseModel) -> dict[str, torch.Tensor]:
    c, cfg = model.config.channels, model.config
    g = torch.Generator().manual_seed(5)
    low, high = torch.tensor(cfg.action_low), torch.tensor(cfg.action_high)
    batch = {"obs": images(c, 1), "next_obs": images(c, 2),
             "action": low + (high - low) * torch.rand(B, cfg.action_dim, generator=g)}  # fmt: skip
    if cfg.n_choices:
        batch["action_choice"] = torch.randint(cfg.n_choices, (B,), generator=g)
    return batch


@pytest.mark.parametrize("domain", sorted(DOMAIN_HEADS))
def test_output_shapes_per_domain(domain: str) -> None:
    model = make(domain)
    cfg = model.config
    out = model(images(cfg.channels, 1), images(cfg.channels, 2))
    assert out.action.shape == out.normalised.shape == (B, cfg.action_dim)
    assert len(model.heads) == len(cfg.head_dims)
    if domain == "two_block":
        assert out.choice_logits is not None and out.choice_logits.shape == (B, 2)
    else:
        assert out.choice_logits is None
    action, choice = model.eval().act(images(cfg.channels, 1), images(cfg.channels, 2))
    assert action.shape == (B, cfg.action_dim)
    assert (choice is None) == (domain != "two_block")


@pytest.mark.parametrize("domain", sorted(DOMAIN_HEADS))
def test_outputs_stay_inside_the_action_range(domain: str) -> None:
    model = make(domain)
    with torch.no_grad():  # saturate every head: the bound must still hold
        for head in model.heads:
            assert isinstance(head, ActionHead)
            head.out.weight.mul_(1e4)
    low, high = (torch.tensor(r) for r in RANGES[domain])
    c = model.config.channels
    action = model(images(c, 3), -images(c, 4)).action
    assert bool((action >= low).all()) and bool((action <= high).all())
    assert (action - low).abs().min() < 1e-3 or (high - action).abs().min() < 1e-3  # saturated


def test_normalise_round_trip() -> None:
    model = make("rope")
    low, high = (torch.tensor(r) for r in RANGES["rope"])
    assert torch.allclose(model.normalise(low), -torch.ones(4))
    assert torch.allclose(model.normalise(high), torch.ones(4))
    a = torch.tensor([[0.2, 1.0, 1.0, 0.0]])
    assert torch.allclose(model.denormalise(model.normalise(a)), a)


def test_paper_head_widths_are_40_and_42() -> None:
    model = InverseModel(InverseConfig.preset("paper"))
    heads = [head for head in model.heads if isinstance(head, ActionHead)]
    hidden = [head.hidden for head in heads]
    assert [(h.in_features, h.out_features) for h in hidden] == [(40, 40), (42, 42)]
    convs = [m.out_channels for m in model.trunk.modules() if isinstance(m, torch.nn.Conv2d)]
    assert convs == [64, 128, 256, 512, 40]
    assert sum(isinstance(m, torch.nn.Dropout) and m.p == 0.5 for m in model.modules()) == 4


def test_input_is_the_difference_image() -> None:
    model = make("block_wall").eval()
    o, o2 = images(3, 1), images(3, 2)
    shifted = model(o + 0.5, o2 + 0.5).action  # same difference, different images
    assert torch.allclose(model(o, o2).action, shifted, atol=1e-6)


@pytest.mark.parametrize("domain", sorted(DOMAIN_HEADS))
def test_loss_is_finite_and_decreases(domain: str) -> None:
    model = make(domain)
    batch = batch_for(model)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    model.eval()  # compare without dropout noise
    before = losses(model, batch)
    assert all(bool(torch.isfinite(v)) for v in before.values())
    assert ("ce" in before) == (domain == "two_block")
    model.train()
    for _ in range(30):
        out = losses(model, batch)
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
    model.eval()
    assert losses(model, batch)["loss"] < 0.8 * before["loss"]


def test_missing_choice_and_bad_action_shape_are_refused() -> None:
    model = make("two_block")
    batch = batch_for(model)
    del batch["action_choice"]
    with pytest.raises(ModelError, match=r"lacks \['action_choice'\]"):
        losses(model, batch)
    batch = batch_for(model)
    batch["action"] = torch.zeros(B, 3)
    with pytest.raises(ModelError, match=r"expected shape \(B, 2\), got \(8, 3\)"):
        losses(model, batch)


def test_range_must_match_the_heads() -> None:
    with pytest.raises(SpecError, match="need 2 entries, got 4 and 4"):
        InverseConfig.preset("debug", head_dims=(2,))
    with pytest.raises(SpecError, match="must exceed action_low"):
        InverseConfig.preset("debug", action_low=(0, 0, 0, 0), action_high=(1, 0, 1, 1))


def test_state_dict_round_trip_gives_identical_outputs() -> None:
    model = make("two_block")
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    buf.seek(0)
    fresh = InverseModel(InverseConfig.from_dict(json.loads(json.dumps(model.config.to_dict()))))
    fresh.load_state_dict(torch.load(buf, weights_only=True))
    o, o2 = images(3, 1), images(3, 2)
    a, b = model.eval()(o, o2), fresh.eval()(o, o2)
    assert torch.equal(a.action, b.action)
    assert a.choice_logits is not None and b.choice_logits is not None
    assert torch.equal(a.choice_logits, b.choice_logits)
