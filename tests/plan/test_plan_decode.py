"""Decoding speed paths: G's fast eval-mode layers are the plain stack's function and weights."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn

from vpa.models.cigan import CIGAN
from vpa.models.common import up_stack
from vpa.models.registry import make_model
from vpa.plan.decode import decode_paths, generate_pairs
from vpa.train.checkpoint import load_model, save

WIDTHS = (32, 16, 8, 4)
TANH_ATOL = 2.5e-7  # 2·sigmoid(2x) − 1 against torch.tanh in float32


def plain_up_stack(in_features: int, widths: tuple[int, ...], out_channels: int) -> nn.Sequential:
    """up_stack as it was before the fast layers: plain ConvTranspose2d and nn.Tanh."""
    layers: list[nn.Module] = []
    prev = in_features
    for i, width in enumerate(widths):
        stride, pad = (1, 0) if i == 0 else (2, 1)
        layers += [nn.ConvTranspose2d(prev, width, 4, stride, pad, bias=False),
                   nn.BatchNorm2d(width), nn.LeakyReLU(0.2)]
        prev = width
    layers += [nn.ConvTranspose2d(prev, out_channels, 4, 2, 1), nn.Tanh()]
    return nn.Sequential(*layers)


def plain_layers(model: CIGAN) -> CIGAN:
    """``model`` with its generator's fast layers swapped back for the plain ones."""
    net = model.generator.net
    net[0].__class__ = nn.ConvTranspose2d
    net[len(net) - 1] = nn.Tanh()
    return model


def test_fast_tanh_is_tanh() -> None:
    tanh = up_stack(6, WIDTHS, 2)[-1].eval()
    x = torch.cat([torch.linspace(-30, 30, 200_001),
                   torch.tensor([0.0, 1e-8, -1e-8, 1e4, -1e4, float("inf"), float("-inf")])])
    with torch.no_grad():
        out = tanh(x.clone())
    assert (out - torch.tanh(x)).abs().max().item() <= TANH_ATOL
    assert out.min().item() == -1.0 and out.max().item() == 1.0  # saturates, never beyond
    assert out[-2].item() == 1.0 and out[-1].item() == -1.0
    assert torch.isnan(tanh(torch.tensor([float("nan")]))).all()
    # train mode, or a gradient: torch.tanh itself, input untouched
    x = torch.randn(2, 6, 64, 64)
    kept = x.clone()
    assert torch.equal(tanh.train()(x), torch.tanh(kept)) and torch.equal(x, kept)
    xg = kept.clone().requires_grad_(True)
    y = tanh.eval()(xg)
    assert torch.equal(y, torch.tanh(kept))
    y.sum().backward()
    assert xg.grad is not None
    torch.testing.assert_close(xg.grad, 1 - torch.tanh(kept) ** 2)


def test_up_stack_keeps_the_plain_stacks_state_dict_and_function() -> None:
    torch.manual_seed(0)
    fast, plain = up_stack(6, WIDTHS, 2), plain_up_stack(6, WIDTHS, 2)
    assert [(k, v.shape) for k, v in fast.state_dict().items()] == \
        [(k, v.shape) for k, v in plain.state_dict().items()]
    for module in fast[1::3]:  # BatchNorm running statistics away from their initial values
        if isinstance(module, nn.BatchNorm2d):
            module.running_mean.normal_(0, 0.1)
            module.running_var.uniform_(0.5, 2.0)
    plain.load_state_dict(fast.state_dict())  # strict: the same keys both ways
    fast.load_state_dict(plain.state_dict())
    code = torch.randn(5, 6, 1, 1)

    fast.eval()
    plain.eval()
    with torch.no_grad():
        y_fast, y_plain = fast(code), plain(code)
    assert y_fast.is_contiguous(memory_format=torch.channels_last)  # the fast path ran
    torch.testing.assert_close(y_fast, y_plain, atol=1e-6, rtol=0)

    fast.train()  # training: the same computation, NCHW, the same gradients
    plain.train()
    y_fast, y_plain = fast(code), plain(code)
    assert y_fast.is_contiguous() and torch.equal(y_fast, y_plain)
    y_fast.square().sum().backward()
    y_plain.square().sum().backward()
    pairs = zip(fast.named_parameters(), plain.parameters(), strict=True)
    for (name, p_fast), p_plain in pairs:
        assert p_fast.grad is not None and p_plain.grad is not None
        assert torch.equal(p_fast.grad, p_plain.grad), name


def test_a_checkpoint_of_the_plain_layout_loads_and_decodes_alike(tmp_path: Path) -> None:
    torch.manual_seed(0)
    old = plain_layers(make_model("cigan", "small", channels=3, z_dim=2))
    save(tmp_path / "last.pt", model_name="cigan", model=old, optimizers={}, epoch=1, step=1)
    new = load_model(tmp_path / "last.pt")  # strict load_state_dict
    assert isinstance(new, CIGAN)
    assert type(new.generator.net[-1]) is not nn.Tanh  # the fast layer, from old weights
    old.eval()
    paths, z = torch.randn(2, 5, new.config.s_dim), torch.randn(2, new.config.z_dim)
    with torch.no_grad():
        torch.testing.assert_close(decode_paths(new, paths, z), decode_paths(old, paths, z),
                                   atol=1e-6, rtol=0)


@pytest.mark.parametrize("context", [False, True])
def test_one_call_and_one_call_per_pair_agree(context: bool) -> None:
    torch.manual_seed(0)
    g = make_model("cigan", "small", channels=3, z_dim=2, context=context).eval()
    ctx = torch.rand(1, 3, 64, 64) * 2 - 1 if context else None
    paths, z = torch.randn(3, 5, g.config.s_dim), torch.randn(3, g.config.z_dim)
    batched = decode_paths(g, paths, z, ctx)
    one_by_one = decode_paths(g, paths, z, ctx, batch_size=1)
    assert batched.shape == (3, 5, 3, 64, 64) and batched.is_contiguous()
    assert batched.abs().max().item() <= 1.0
    torch.testing.assert_close(batched, one_by_one, atol=1e-5, rtol=1e-4)
    s, s2 = paths[:, 0], paths[:, 1]
    o, o2 = generate_pairs(g, s, s2, z, ctx)  # one call: views of G's output
    o_1, o2_1 = generate_pairs(g, s, s2, z, ctx, batch_size=1)
    torch.testing.assert_close(o, o_1, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(o2, o2_1, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(o, batched[:, 0])
