"""What every model file shares: batch keys, config checks, input checks, the DCGAN blocks.

Shape legend: B batch, C image channels, W base width, H hidden width. Images are float
tensors in [-1, 1], (B, C, 64, 64).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence
from typing import Final

import torch
from torch import Tensor, nn
from torch.nn.utils.parametrizations import spectral_norm as _spectral_norm

from vpa.errors import ModelError

# --- batch keys the loss functions read (the data layer fills them) ---------------------------
OBS: Final = "obs"  # (B, C, 64, 64) observation o
NEXT_OBS: Final = "next_obs"  # (B, C, 64, 64) observation o' one step later
CONTEXT: Final = "context"  # (B, C, 64, 64) the obstacles alone (C3IGAN)
ACTION: Final = "action"  # (B, A) continuous action parts, in env units
ACTION_CHOICE: Final = "action_choice"  # (B,) int64 discrete part (which block)
GEN_OBS: Final = "gen_obs"  # (B, C, 64, 64) generated o (classifier negatives)
GEN_NEXT_OBS: Final = "gen_next_obs"  # (B, C, 64, 64) generated o'
STATE: Final = "state"  # (B, S) vector state: true positions or a VAE embedding
GOAL: Final = "goal"  # (B, S) goal in the same space
REWARD: Final = "reward"  # (B,)
NEXT_STATE: Final = "next_state"  # (B, S)
DONE: Final = "done"  # (B,) 1.0 where the episode ended at next_state
TARGET: Final = "target"  # (B,) precomputed Bellman target (fitted Q-iteration)

Rng = torch.Generator | None  # random source, on the device of the tensors it draws beside
Batch = Mapping[str, Tensor]  # what a loss function reads: batch key -> tensor
Losses = dict[str, Tensor]  # what it returns: "loss" (to minimise) and logged scalars

IMAGE_SIZE: Final = 64


# --- config checks -----------------------------------------------------------------------------
def check_range(low: Sequence[float], high: Sequence[float], dim: int) -> list[str]:
    """Problems with an action range of ``dim`` entries (empty list when it is valid)."""
    found = []
    if len(low) != dim or len(high) != dim:
        found.append(f"action_low/action_high need {dim} entries, got {len(low)} and {len(high)}")
    elif any(h <= lo for lo, h in zip(low, high, strict=True)):
        found.append(f"action_high {list(high)} must exceed action_low {list(low)}")
    return found


# --- input checks ------------------------------------------------------------------------------
def check_images(x: Tensor, channels: int, name: str) -> None:
    """Raise ModelError unless ``x`` is (B, channels, 64, 64).

    Raises:
        ModelError: wrong rank, channel count or image size.
    """
    want = (channels, IMAGE_SIZE, IMAGE_SIZE)
    if x.dim() != 4 or tuple(x.shape[1:]) != want:
        raise ModelError(f"{name}: expected shape (B, {channels}, 64, 64), got {tuple(x.shape)}")


def check_vectors(x: Tensor, dim: int, name: str) -> None:
    """Raise ModelError unless ``x`` is (B, dim)."""
    if x.dim() != 2 or x.shape[1] != dim:
        raise ModelError(f"{name}: expected shape (B, {dim}), got {tuple(x.shape)}")


def require(batch: Mapping[str, Tensor], keys: Sequence[str], what: str) -> None:
    """Raise ModelError naming every key of ``keys`` missing from ``batch``."""
    missing = [k for k in keys if k not in batch]
    if missing:
        raise ModelError(f"{what}: batch lacks {missing!r}; it has {sorted(batch)!r}")


# --- DCGAN blocks ------------------------------------------------------------------------------
def _init(layer: nn.Module) -> nn.Module:
    # DCGAN initialisation (as in the Causal InfoGAN code): N(0, 0.02) convs, N(1, 0.02) BN.
    if isinstance(layer, nn.Conv2d | nn.ConvTranspose2d | nn.Linear):
        nn.init.normal_(layer.weight, 0.0, 0.02)
        if layer.bias is not None:
            nn.init.zeros_(layer.bias)
    elif isinstance(layer, nn.BatchNorm2d):
        nn.init.normal_(layer.weight, 1.0, 0.02)
        nn.init.zeros_(layer.bias)
    return layer


def down_stack(
    in_channels: int,
    widths: Sequence[int],
    *,
    batchnorm: bool = True,
    spectral_norm: bool = False,
    dropout: float = 0.0,
    dcgan_init: bool = True,
) -> nn.Sequential:
    """Stride-2 4x4 convolutions, LeakyReLU(0.2): (B, in, 64, 64) -> (B, widths[-1], 4, 4).

    Args:
        in_channels: input channels.
        widths: output channels per layer (four layers take 64x64 to 4x4).
        batchnorm: BatchNorm after every convolution.
        spectral_norm: wrap every convolution in spectral normalisation.
        dropout: dropout probability after every activation (0 disables).
        dcgan_init: N(0, 0.02) weights (GAN parts); False keeps PyTorch's default, which
            keeps the signal alive through a stack without BatchNorm.

    Returns:
        The stack.
    """
    layers: list[nn.Module] = []
    prev = in_channels
    for width in widths:
        conv: nn.Module = nn.Conv2d(prev, width, 4, 2, 1, bias=not batchnorm)
        conv = _init(conv) if dcgan_init else conv
        layers.append(_spectral_norm(conv) if spectral_norm else conv)
        if batchnorm:
            layers.append(_init(nn.BatchNorm2d(width)))
        layers.append(nn.LeakyReLU(0.2))
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        prev = width
    return nn.Sequential(*layers)


class _UpConv0(nn.ConvTranspose2d):
    """up_stack's first layer: channels-last output in eval mode on the CPU without autograd.

    The transposed convolutions after it then run oneDNN's channels-last kernels, which on
    the 2-core benchmark CPU cut a batched 128-pair decode by about a quarter
    (tools/bench_plan.py). Train mode and gradients keep NCHW, so training is unchanged.
    Same parameters and state_dict keys as nn.ConvTranspose2d.
    """

    def forward(self, input: Tensor, output_size: list[int] | None = None) -> Tensor:
        """ConvTranspose2d.forward; channels-last out in eval mode on the CPU, gradient-free."""
        out = super().forward(input, output_size)
        if not self.training and out.device.type == "cpu" and not out.requires_grad:
            out = out.contiguous(memory_format=torch.channels_last)
        return out


class _Tanh(nn.Module):
    """nn.Tanh, computed in place as 2·sigmoid(2x) − 1 in eval mode on the CPU without autograd.

    The same function (float32 results within 2.4e-7 of torch.tanh, still in [-1, 1]).
    On the benchmark CPU torch.tanh is several times slower per element than sigmoid, and
    working in place spares a fresh (B, 2C, 64, 64) buffer and its page faults. In train
    mode, with autograd or off the CPU it is torch.tanh, as before. In place, like
    nn.ReLU(inplace=True): only for a tensor nothing else reads, as in up_stack. No
    parameters, so state_dicts are unchanged.
    """

    def forward(self, x: Tensor) -> Tensor:
        """tanh(x)."""
        if self.training or x.device.type != "cpu" or x.requires_grad:
            return torch.tanh(x)
        return x.mul_(2.0).sigmoid_().mul_(2.0).sub_(1.0)


def up_stack(in_features: int, widths: Sequence[int], out_channels: int) -> nn.Sequential:
    """DCGAN decoder: (B, in, 1, 1) -> (B, out_channels, 64, 64) in [-1, 1].

    A 4x4 transposed convolution takes 1x1 to 4x4, then one stride-2 layer per width after the
    first and a last one to ``out_channels`` (five layers in all for four widths), each with
    BatchNorm and LeakyReLU(0.2), the last with Tanh.

    In eval mode on the CPU without autograd (planning), the first layer hands on
    channels-last activations and the Tanh is 2·sigmoid(2x) − 1 in place (``_UpConv0``,
    ``_Tanh``): the same function, faster there. Layer indices, hence state_dict keys, are
    those of the plain stack.
    """
    layers: list[nn.Module] = []
    prev = in_features
    for i, width in enumerate(widths):
        stride, pad = (1, 0) if i == 0 else (2, 1)
        conv = _UpConv0 if i == 0 else nn.ConvTranspose2d
        layers += [
            _init(conv(prev, width, 4, stride, pad, bias=False)),
            _init(nn.BatchNorm2d(width)),
            nn.LeakyReLU(0.2),
        ]
        prev = width
    layers += [_init(nn.ConvTranspose2d(prev, out_channels, 4, 2, 1)), _Tanh()]
    return nn.Sequential(*layers)


def mlp(in_features: int, hidden: Sequence[int], out_features: int) -> nn.Sequential:
    """Linear layers with ReLU between them: (B, in) -> (B, out)."""
    layers: list[nn.Module] = []
    prev = in_features
    for width in hidden:
        layers += [nn.Linear(prev, width), nn.ReLU()]
        prev = width
    layers.append(nn.Linear(prev, out_features))
    return nn.Sequential(*layers)


def widths(base: int) -> tuple[int, int, int, int]:
    """Channel widths of a four-layer stack from base width W: (W, 2W, 4W, 8W)."""
    return (base, 2 * base, 4 * base, 8 * base)


def n_params(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


_NOISE_SHARD: tuple[int, int] | None = None  # (rank, processes) inside noise_shard()


@contextlib.contextmanager
def noise_shard(rank: int, size: int) -> Iterator[None]:
    """Within the block, batch noise is drawn for the global batch and sliced to this rank.

    A training step on process ``rank`` of ``size`` holds rows ``[rank*B, (rank+1)*B)`` of a
    global batch of ``size*B``; drawing the global batch's noise and keeping those rows gives
    each row the noise it gets in one process, so N processes train as one does.
    """
    global _NOISE_SHARD
    saved, _NOISE_SHARD = _NOISE_SHARD, (rank, size) if size > 1 else None
    try:
        yield
    finally:
        _NOISE_SHARD = saved


def current_noise_shard() -> tuple[int, int] | None:
    """(rank, processes) inside :func:`noise_shard`, else None."""
    return _NOISE_SHARD


def standard_normal(shape: Sequence[int], like: Tensor, generator: Rng) -> Tensor:
    """N(0, I) noise of ``shape`` (dim 0: the batch) on ``like``'s device and dtype."""
    if _NOISE_SHARD is None or not shape:
        return torch.randn(*shape, generator=generator, device=like.device, dtype=like.dtype)
    rank, size = _NOISE_SHARD
    b = shape[0]
    full = torch.randn(b * size, *shape[1:], generator=generator, device=like.device,
                       dtype=like.dtype)
    return full[rank * b:(rank + 1) * b]


@contextlib.contextmanager
def frozen(module: nn.Module) -> Iterator[None]:
    """Within the block, ``module``'s parameters take no gradient (inputs still do)."""
    flags = [p.requires_grad for p in module.parameters()]
    module.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in zip(module.parameters(), flags, strict=True):
            p.requires_grad_(flag)
