"""Transition classifier c(o, o') -> probability that the pair is a feasible one-step move.

Used to prune A* transitions (paper, IV-B) and to score plans, s = (beta + c)^2 + alpha f
(appendix, plan autoselection). Trained apart from the CIGAN's D, which overfits to calling
every generated pair fake.

Shape legend:
    B batch, C image channels, W base width, G generated pairs, N = all pairs of a step.
    o, o2     (B, C, 64, 64)  an observation pair
    pair      (B, 2C, 64, 64) o and o2 stacked on channels
    logits    (B,)            log-odds of "feasible transition"
    labels    (N,)            1.0 positive, 0.0 negative

Training pairs: positives are real one-step pairs, perturbed (the same small pixel shift for
both images, independent Gaussian noise on each) so they look more like generated images;
negatives are random pairs (the batch's next images shuffled, perturbed the same way, so that
only the pairing tells them from positives) and, when given, generated pairs.
"""

from __future__ import annotations

import dataclasses

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from vpa.config import Config, bounded
from vpa.errors import ModelError
from vpa.models.common import (
    GEN_NEXT_OBS,
    GEN_OBS,
    IMAGE_SIZE,
    NEXT_OBS,
    OBS,
    Batch,
    Losses,
    Rng,
    check_images,
    down_stack,
    require,
    standard_normal,
    widths,
)


# --- blocks --------------------------------------------------------------------------------
def shift_images(x: Tensor, dy: Tensor, dx: Tensor) -> Tensor:
    """Shift each image by whole pixels, repeating the edge: (B, C, 64, 64), (B,), (B,).

    Positive ``dy`` moves content down, positive ``dx`` moves it right.
    """
    grid = torch.arange(IMAGE_SIZE, device=x.device)
    rows = (grid[None] - dy[:, None]).clamp(0, IMAGE_SIZE - 1)  # (B, 64)
    cols = (grid[None] - dx[:, None]).clamp(0, IMAGE_SIZE - 1)  # (B, 64)
    b = torch.arange(x.shape[0], device=x.device)[:, None, None]  # (B, 1, 1)
    hwc = x.permute(0, 2, 3, 1)[b, rows[:, :, None], cols[:, None, :]]  # (B, 64, 64, C)
    return hwc.permute(0, 3, 1, 2)  # (B, C, 64, 64)


def perturb_pairs(
    o: Tensor, o2: Tensor, *, max_shift_px: int, noise_std: float, generator: Rng = None
) -> tuple[Tensor, Tensor]:
    """Perturb positive pairs: one random shift in [-k, k] px per pair, noise per image.

    Args:
        o: (B, C, 64, 64).
        o2: (B, C, 64, 64).
        max_shift_px: k; 0 disables the shift.
        noise_std: std of added Gaussian noise; 0 disables it.
        generator: random source.

    Returns:
        The perturbed (o, o2), clamped to [-1, 1].
    """
    if max_shift_px > 0:
        shape, span = (2, o.shape[0]), 2 * max_shift_px + 1
        dy, dx = (
            torch.randint(span, shape, generator=generator, device=o.device) - max_shift_px
        )  # (B,) each
        o, o2 = shift_images(o, dy, dx), shift_images(o2, dy, dx)
    if noise_std > 0:
        o = o + noise_std * standard_normal(o.shape, o, generator)
        o2 = o2 + noise_std * standard_normal(o2.shape, o2, generator)
    return o.clamp(-1.0, 1.0), o2.clamp(-1.0, 1.0)


def shuffled_pairs(o: Tensor, o2: Tensor, generator: Rng = None) -> tuple[Tensor, Tensor]:
    """Random negative pairs (o_i, o2_j), j != i, from a batch of real pairs: B >= 2.

    Raises:
        ModelError: fewer than two pairs.
    """
    n = o.shape[0]
    if n < 2:
        raise ModelError(f"shuffled_pairs: need a batch of at least 2 pairs, got {n}")
    order = torch.randperm(n, generator=generator, device=o.device)  # (B,)
    step = int(torch.randint(1, n, (1,), generator=generator, device=o.device))
    # Rolling a permutation by 0 < step < n maps no index to itself: no true pair survives.
    return o[order], o2[order.roll(step)]


def make_training_pairs(
    o: Tensor,
    o2: Tensor,
    config: ClassifierConfig,
    *,
    gen_o: Tensor | None = None,
    gen_o2: Tensor | None = None,
    generator: Rng = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Positives (perturbed real pairs), random negatives and optional generated negatives.

    Args:
        o: (B, C, 64, 64) real observations.
        o2: (B, C, 64, 64) their one-step successors.
        config: gives the perturbation sizes.
        gen_o: (G, C, 64, 64) generated first images (negatives), or None.
        gen_o2: (G, C, 64, 64) generated second images, or None.
        generator: random source.

    Returns:
        (o, o2, labels): (N, C, 64, 64) twice and (N,) floats, positives first.

    Raises:
        ModelError: only one of ``gen_o``/``gen_o2`` given, or B < 2.
    """
    if (gen_o is None) != (gen_o2 is None):
        raise ModelError("make_training_pairs: give both gen_o and gen_o2, or neither")
    pos = perturb_pairs(
        o, o2, max_shift_px=config.max_shift_px, noise_std=config.noise_std, generator=generator
    )
    # Random negatives are real images too: perturb them exactly like the positives, or the
    # perturbation itself gives the label away (a classifier trained with clean random
    # negatives learned "noisy = feasible" and called every clean held-out pair infeasible).
    neg_o, neg_o2 = shuffled_pairs(o, o2, generator)
    negs = [perturb_pairs(neg_o, neg_o2, max_shift_px=config.max_shift_px,
                          noise_std=config.noise_std, generator=generator)]
    if gen_o is not None and gen_o2 is not None:
        negs.append((gen_o, gen_o2))
    firsts = torch.cat([pos[0], *(a for a, _ in negs)])  # (N, C, 64, 64)
    seconds = torch.cat([pos[1], *(b for _, b in negs)])  # (N, C, 64, 64)
    labels = torch.zeros(firsts.shape[0], device=o.device)
    labels[: o.shape[0]] = 1.0
    return firsts, seconds, labels


# --- config --------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ClassifierConfig(Config):
    """Sizes and positive-perturbation settings of the transition classifier.

    Attributes:
        channels: C: image channels (3 block domains, 1 rope).
        width: W: conv filters (W, 2W, 4W, 8W) on the pair, as the CIGAN discriminator.
        batchnorm: BatchNorm after every convolution.
        dropout: Dropout after every conv layer (0 disables).
        max_shift_px: Largest pixel shift applied to positive pairs (0 disables).
        noise_std: Std of Gaussian noise added to positive images, [-1, 1] units (0
            disables).
    """

    channels: int = bounded(3, ge=1)
    width: int = bounded(64, ge=1)
    batchnorm: bool = True
    dropout: float = bounded(0.0, ge=0.0, lt=1.0)
    max_shift_px: int = bounded(2, ge=0, lt=IMAGE_SIZE // 2)
    noise_std: float = bounded(0.05, ge=0.0)


PRESETS: dict[str, ClassifierConfig] = {
    "debug": ClassifierConfig(width=4),
    # No BatchNorm: with it, held-out pairs scored in eval mode (running statistics, as the
    # planner scores them) lost half their positives against train-mode scoring (two-block:
    # 53% vs 100%); without it, 97% held-out accuracy after 200 steps.
    "small": ClassifierConfig(width=16, batchnorm=False),
    # Not sized in the paper: the Causal InfoGAN discriminator's filters (64..512).
    "paper": ClassifierConfig(),
}
ClassifierConfig.PRESET_TABLE = PRESETS


# --- model ---------------------------------------------------------------------------------
class TransitionClassifier(nn.Module):
    """c(o, o'): is (o, o') a feasible one-step transition?"""

    def __init__(self, config: ClassifierConfig):
        super().__init__()
        self.config = config
        c = config
        self.net = nn.Sequential(
            # DCGAN's N(0, 0.02) weights need BatchNorm after them; without it PyTorch's
            # default initialisation keeps the signal alive through the stack.
            down_stack(2 * c.channels, widths(c.width), batchnorm=c.batchnorm, dropout=c.dropout,
                       dcgan_init=c.batchnorm),
            nn.Conv2d(8 * c.width, 1, 4),  # (B, 8W, 4, 4) -> (B, 1, 1, 1)
            nn.Flatten(0),  # (B,)
        )

    def forward(self, o: Tensor, o2: Tensor) -> Tensor:
        """Logits (B,) for pairs 2 x (B, C, 64, 64).

        Raises:
            ModelError: wrong shapes.
        """
        check_images(o, self.config.channels, "classifier(o)")
        check_images(o2, self.config.channels, "classifier(o2)")
        return self.net(torch.cat([o, o2], dim=1))  # (B, 2C, 64, 64) -> (B,)

    def prob(self, o: Tensor, o2: Tensor) -> Tensor:
        """Probability (B,) that each pair is a feasible transition."""
        return torch.sigmoid(self(o, o2))


# --- losses --------------------------------------------------------------------------------
def losses(model: TransitionClassifier, batch: Batch, *, generator: Rng = None) -> Losses:
    """Class-balanced BCE over perturbed positives and random (+ generated) negatives.

    Args:
        model: the classifier.
        batch: ``obs``, ``next_obs`` (B, C, 64, 64), B >= 2; optionally ``gen_obs`` and
            ``gen_next_obs`` (G, C, 64, 64) as extra negatives.
        generator: random source for perturbations and shuffling.

    Returns:
        ``loss`` (mean of the positive and the negative BCE), ``accuracy``, ``p_pos``, ``p_neg``.

    Raises:
        ModelError: the batch lacks a key.
    """
    require(batch, [OBS, NEXT_OBS], "classifier losses")
    o, o2, labels = make_training_pairs(
        batch[OBS], batch[NEXT_OBS], model.config,
        gen_o=batch.get(GEN_OBS), gen_o2=batch.get(GEN_NEXT_OBS), generator=generator,
    )  # fmt: skip
    logits = model(o, o2)  # (N,)
    per_pair = F.binary_cross_entropy_with_logits(logits, labels, reduction="none")  # (N,)
    pos, neg = labels > 0.5, labels < 0.5
    # Balance the classes: negatives outnumber positives once generated pairs come in.
    loss = 0.5 * (per_pair[pos].mean() + per_pair[neg].mean())
    p = torch.sigmoid(logits).detach()
    return {
        "loss": loss,
        "accuracy": ((p > 0.5).float() == labels).float().mean(),
        "p_pos": p[pos].mean(),
        "p_neg": p[neg].mean(),
    }
