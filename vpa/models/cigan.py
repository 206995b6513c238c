"""Causal InfoGAN (CIGAN) and its context-conditional form C3IGAN (paper, sections III-B, IV-A).

Shape legend:
    B batch, C image channels (3 block domains, 1 rope), S latent state size, Z noise size
    (0 = no noise, as for the rope), E context embedding size, W base width, N samples.
    o, o2     (B, C, 64, 64)   an observation pair (o2 is o')
    pair      (B, 2C, 64, 64)  o and o2 stacked on channels: what G emits and D judges
    s, s2     (B, S)           s ~ P(s) = N(0, I), s2 ~ P(s'|s) = N(s + delta(s), sigma(s)^2)
    z         (B, Z)           z ~ N(0, I)
    context   (B, C, 64, 64)   the obstacles alone (C3IGAN only)

C3IGAN: G also reads an embedding of the context and draws only the movable object; its
output is added to the context pixel-wise (in [0, 1] intensity, then back to [-1, 1], so
that two dark backgrounds do not add up to "darker than black") and clamped before D and Q
see it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Iterator

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from vpa.config import Config, bounded
from vpa.errors import ModelError
from vpa.models.common import (
    CONTEXT,
    NEXT_OBS,
    OBS,
    Batch,
    Losses,
    Rng,
    check_images,
    check_vectors,
    down_stack,
    frozen,
    mlp,
    require,
    standard_normal,
    up_stack,
    widths,
)


# --- blocks --------------------------------------------------------------------------------
class Transition(nn.Module):
    """Latent dynamics P(s'|s) = N(s + delta(s), diag sigma(s)^2), delta and sigma learned."""

    def __init__(
        self, s_dim: int, hidden: tuple[int, ...], max_delta: float, std_range: tuple[float, float]
    ):
        super().__init__()
        self.net = mlp(s_dim, hidden, 2 * s_dim)
        self.max_delta = max_delta
        self.min_std, self.max_std = std_range

    def forward(self, s: Tensor) -> tuple[Tensor, Tensor]:
        """Return (delta, sigma), each (B, S); both bounded so a bad step cannot blow up G."""
        raw_delta, raw_std = self.net(s).chunk(2, dim=1)  # (B, 2S) -> 2 x (B, S)
        delta = self.max_delta * torch.tanh(raw_delta)
        std = self.min_std + (self.max_std - self.min_std) * torch.sigmoid(raw_std)
        return delta, std

    def rsample(self, s: Tensor, n: int, generator: Rng = None) -> Tensor:
        """Reparametrised samples s' ~ P(s'|s): (B, S) -> (B, n, S)."""
        delta, std = self(s)
        eps = standard_normal((s.shape[0], n, s.shape[1]), s, generator)  # (B, n, S)
        return (s + delta).unsqueeze(1) + std.unsqueeze(1) * eps  # (B, 1, S) + (B, n, S)

    def log_prob(self, s: Tensor, s2: Tensor) -> Tensor:
        """log P(s2|s) summed over latent dimensions: (B, S), (B, S) -> (B,)."""
        delta, std = self(s)
        return _gaussian_log_prob(s2, s + delta, std.log())


class Posterior(nn.Module):
    """Q(s|o): a diagonal Gaussian over s from one image (the CIGAN posterior network)."""

    def __init__(self, channels: int, width: int, hidden: int, s_dim: int):
        super().__init__()
        self.trunk = down_stack(channels, widths(width))  # (B, C, 64, 64) -> (B, 8W, 4, 4)
        self.head = nn.Sequential(
            nn.Conv2d(8 * width, hidden, 4, bias=False), nn.BatchNorm2d(hidden), nn.LeakyReLU(0.2)
        )  # (B, 8W, 4, 4) -> (B, H, 1, 1)
        self.out = nn.Linear(hidden, 2 * s_dim)

    def forward(self, o: Tensor) -> tuple[Tensor, Tensor]:
        """Return (mean, log_std), each (B, S)."""
        h = self.head(self.trunk(o)).flatten(1)  # (B, H, 1, 1) -> (B, H)
        mean, log_std = self.out(h).chunk(2, dim=1)  # (B, 2S) -> 2 x (B, S)
        return mean, log_std.clamp(-5.0, 2.0)

    def log_prob(self, o: Tensor, s: Tensor) -> Tensor:
        """log Q(s|o) summed over latent dimensions: (B, C, 64, 64), (B, S) -> (B,)."""
        mean, log_std = self(o)
        return _gaussian_log_prob(s, mean, log_std)


class Generator(nn.Module):
    """G(z, s, s' [, context]) -> pair (B, 2C, 64, 64), before any compositing."""

    def __init__(self, cfg: CIGANConfig):
        super().__init__()
        self.context_encoder: nn.Module | None = None
        in_features = cfg.z_dim + 2 * cfg.s_dim
        if cfg.context:
            # (B, C, 64, 64) -> (B, 8W', 4, 4) -> (B, 8W' * 16) -> (B, E)
            self.context_encoder = nn.Sequential(
                down_stack(cfg.channels, widths(cfg.context_width)),
                nn.Flatten(),
                nn.Linear(8 * cfg.context_width * 16, cfg.context_dim),
            )
            in_features += cfg.context_dim
        self.net = up_stack(in_features, widths(cfg.width)[::-1], 2 * cfg.channels)

    def forward(self, s: Tensor, s2: Tensor, z: Tensor, context: Tensor | None) -> Tensor:
        """Return the raw pair (B, 2C, 64, 64) in [-1, 1]."""
        parts = [z, s, s2]
        if self.context_encoder is not None and context is not None:
            parts.append(self.context_encoder(context))  # (B, E)
        code = torch.cat(parts, dim=1)[:, :, None, None]  # (B, Z+2S[+E]) -> (B, Z+2S[+E], 1, 1)
        return self.net(code)  # (B, 2C, 64, 64)


class PairDiscriminator(nn.Module):
    """D(o, o'): a logit that the pair is a real transition."""

    def __init__(self, channels: int, width: int, batchnorm: bool, spectral_norm: bool):
        super().__init__()
        self.trunk = down_stack(
            2 * channels, widths(width), batchnorm=batchnorm, spectral_norm=spectral_norm
        )
        out = nn.Conv2d(8 * width, 1, 4)  # (B, 8W, 4, 4) -> (B, 1, 1, 1)
        self.out = nn.utils.parametrizations.spectral_norm(out) if spectral_norm else out

    def forward(self, o: Tensor, o2: Tensor) -> Tensor:
        """Return logits (B,)."""
        pair = torch.cat([o, o2], dim=1)  # (B, 2C, 64, 64)
        return self.out(self.trunk(pair)).flatten()  # (B, 1, 1, 1) -> (B,)


def _gaussian_log_prob(x: Tensor, mean: Tensor, log_std: Tensor) -> Tensor:
    # (B, S) -> (B,): diagonal Gaussian density, summed over dimensions.
    return (-0.5 * ((x - mean) / log_std.exp()) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(1)


def composite(raw: Tensor, context: Tensor) -> Tensor:
    """Add generated pixels to the context in [0, 1] intensity: (B, kC, 64, 64), (B, C, 64, 64).

    ``raw`` may hold k images on its channels (a pair: k = 2); each is added to the context.
    """
    k = raw.shape[1] // context.shape[1]
    backdrop = context.repeat(1, k, 1, 1)  # (B, C, 64, 64) -> (B, kC, 64, 64)
    # ((raw+1)/2 + (ctx+1)/2) * 2 - 1 = raw + ctx + 1, clamped to the image range.
    return (raw + backdrop + 1.0).clamp(-1.0, 1.0)


# --- config --------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class CIGANConfig(Config):
    """Sizes, switches and loss weights of a (C3)IGAN. Defaults: the appendix rope model.

    Attributes:
        channels: C: image channels (3 block domains, 1 rope).
        s_dim: S: latent state size (10 in the paper's rope model).
        z_dim: Z: noise size; 0 drops z, as the paper does for the rope.
        width: W: D and Q use (W, 2W, 4W, 8W) filters, G (8W, 4W, 2W, W); 64 blocks, 128
            rope.
        posterior_hidden: Width of Q's last hidden layer (as in the CIGAN code).
        transition_hidden: Hidden widths of the transition MLP giving delta(s) and sigma(s).
        max_delta: Bound on |delta| per dimension (tanh-scaled), a safety net beside the
            magnitude loss.
        min_std: Lower bound on sigma(s) per dimension (keeps log P(s'|s) finite).
        max_std: Upper bound on sigma(s) per dimension.
        context: C3IGAN: condition G on the context image and composite its output onto the
            context.
        context_width: Base width of the context encoder's conv stack (unused unless
            ``context``).
        context_dim: E: context embedding size fed to G (unused unless ``context``).
        d_batchnorm: BatchNorm in D after every convolution (appendix table).
        spectral_norm: Spectral normalisation on every convolution of D (appendix).
        instance_noise: Add Gaussian noise to every image D sees (appendix).
        instance_noise_start: Instance noise std at epoch 0 (in [-1, 1] pixel units).
        instance_noise_anneal_epochs: Epochs over which the instance noise std falls
            linearly to 0.
        label_smoothing: One-sided label smoothing: real pairs get target ``real_label`` in
            D's loss.
        real_label: Target of real pairs when ``label_smoothing`` is on.
        info_weight_start: lambda at epoch 0 (appendix: 0.01).
        info_weight_step: lambda increment (appendix: +0.01 ...).
        info_weight_every: ... every this many epochs (appendix: 5).
        info_weight_max: Cap on lambda (appendix: 0.1 on the blocks; higher hurt image
            quality).
        transition_weight: Weight of the loss on |delta| and sigma (CIGAN code: transw =
            0.1).
        recon_weight: Weight of a reconstruction term on real pairs, |G(z, Q(o), Q(o')) -
            (o, o')|_1 (0 = the paper's CIGAN). Not in the paper: it makes G cover the
            recorded frames, so that encoding a real start or goal lands on an image of the
            object rather than an empty table.
        interp_fraction: Share of each generated batch whose s lies between the encodings
            Q(o) of two real frames, at a uniform random point, instead of coming from the
            prior (0 = the paper). Not in the paper: D then judges the states a linear plan
            between real frames passes through, so G learns to draw the object there rather
            than fade it out.
        recon_balance: Average the reconstruction L1 over foreground and background pixels
            separately and weigh the two halves equally (``foreground_l1``). Foreground:
            pixels that differ from the static scene (the per-pixel median of the batch) by
            over 0.2 summed over channels. A block covers ~0.5% of the image, so a plain
            pixel mean hardly asks for it. The model keeps a running scene image
            (``CIGAN.scene``) so that encoding can weigh pixels alike.
        recon_fg_share: With ``recon_balance``: the weight of the foreground mean in the
            reconstruction L1 (the background mean gets the rest). 0.5 weighs the halves
            equally; a thin object (the rope, ~3% of the frame) then counts ~35x per pixel,
            and under L1 G paints every pixel where it is over ~3% likely (the rope drawn 3x
            its area). Lower asks less.
    """

    channels: int = bounded(1, ge=1)
    s_dim: int = bounded(10, ge=1)
    z_dim: int = bounded(0, ge=0)
    width: int = bounded(128, ge=1)
    posterior_hidden: int = bounded(128, ge=1)
    transition_hidden: tuple[int, ...] = bounded((64, 64), ge=1)
    max_delta: float = bounded(0.5, gt=0.0)
    min_std: float = bounded(1e-3, gt=0.0)
    max_std: float = 0.5
    context: bool = False
    context_width: int = bounded(32, ge=1)
    context_dim: int = bounded(32, ge=1)
    d_batchnorm: bool = True
    spectral_norm: bool = True
    instance_noise: bool = True
    instance_noise_start: float = bounded(0.1, ge=0.0)
    instance_noise_anneal_epochs: int = bounded(50, ge=1)
    label_smoothing: bool = True
    real_label: float = bounded(0.9, gt=0.5, le=1.0)
    info_weight_start: float = bounded(0.01, ge=0.0)
    info_weight_step: float = bounded(0.01, ge=0.0)
    info_weight_every: int = bounded(5, ge=1)
    info_weight_max: float = bounded(0.1, ge=0.0)
    transition_weight: float = bounded(0.1, ge=0.0)
    recon_weight: float = bounded(0.0, ge=0.0)
    interp_fraction: float = bounded(0.0, ge=0.0, le=1.0)
    recon_balance: bool = True
    recon_fg_share: float = bounded(0.5, gt=0.0, lt=1.0)

    def problems(self) -> list[str]:
        """Cross-field problems (the bounds of each field are checked by the base)."""
        if not self.min_std < self.max_std:
            return [f"min_std {self.min_std} must be below max_std {self.max_std}"]
        return []


PRESETS: dict[str, CIGANConfig] = {
    # Tiny: a forward + backward takes milliseconds (tests, CI).
    "debug": CIGANConfig(channels=3, s_dim=4, z_dim=2, width=4, posterior_hidden=8,
                         transition_hidden=(8,), context_width=2, context_dim=4),
    # Trains on a 2-core CPU in minutes on 64x64 images; the domain's profile sets the
    # rope's fields (vpa.domains). Unlike the appendix table, D has no BatchNorm (spectral
    # normalisation only): D sees real and generated pairs in separate batches, and with
    # BatchNorm this small G hid s in a global tint the batch statistics normalise away. The
    # schedule is compressed to the CPU's few thousand steps: instance noise gone after 4
    # epochs, the information weight raised every epoch. Also unlike the paper, G and Q
    # learn to reproduce real pairs (recon_weight 10, balanced over object and scene
    # pixels), so that encoding a real start or goal lands on an image of the object.
    # Measurements: docs/findings.md, "The generative model".
    "small": CIGANConfig(channels=3, s_dim=10, z_dim=2, width=16, posterior_hidden=32,
                         transition_hidden=(32, 32), context_width=8, context_dim=16,
                         d_batchnorm=False, instance_noise_anneal_epochs=4,
                         info_weight_every=1, recon_weight=10.0),
    # Appendix table III: the rope model (filters 128..1024, S = 10, no z, one channel).
    "paper": CIGANConfig(),
    # The block domains: half the rope filters; S and Z as in the Causal InfoGAN code (7, 2).
    "paper_blocks": CIGANConfig(channels=3, s_dim=7, z_dim=2, width=64),
}  # fmt: skip
CIGANConfig.PRESET_TABLE = PRESETS


def info_weight(config: CIGANConfig, epoch: int) -> float:
    """lambda(epoch): ``start`` raised by ``step`` every ``every`` epochs, capped at ``max``."""
    steps = epoch // config.info_weight_every
    raised = config.info_weight_start + config.info_weight_step * steps
    return round(min(config.info_weight_max, raised), 10)  # round: 0.01 * k float noise


def instance_noise_std(config: CIGANConfig, epoch: int) -> float:
    """Instance noise std at ``epoch``: linear from ``instance_noise_start`` to 0, or 0 if off."""
    if not config.instance_noise:
        return 0.0
    return config.instance_noise_start * max(0.0, 1.0 - epoch / config.instance_noise_anneal_epochs)


# --- model ---------------------------------------------------------------------------------
class CIGAN(nn.Module):
    """Causal InfoGAN; C3IGAN when ``config.context``.

    Train G, Q and the transition with one optimiser (``generator_parameters``) on
    ``g_loss``, and D with another (``discriminator_parameters``) on ``d_loss``; the CIGAN
    code uses Adam, lr 2e-4, betas (0.5, 0.999).
    """

    def __init__(self, config: CIGANConfig):
        super().__init__()
        self.config = config
        c = config
        self.generator = Generator(c)
        self.discriminator = PairDiscriminator(c.channels, c.width, c.d_batchnorm, c.spectral_norm)
        self.posterior = Posterior(c.channels, c.width, c.posterior_hidden, c.s_dim)
        self.transition = Transition(
            c.s_dim, c.transition_hidden, c.max_delta, (c.min_std, c.max_std)
        )
        if c.recon_weight > 0 and c.recon_balance:
            # The static scene (B = 1), a running per-pixel median of the training frames;
            # only models trained with the balanced reconstruction have it (old checkpoints
            # keep their keys). scene_updates counts the batches folded in.
            self.register_buffer("scene", torch.zeros(1, c.channels, 64, 64))
            self.register_buffer("scene_updates", torch.zeros(()))

    def scene_image(self) -> Tensor | None:
        """The running scene image (1, C, 64, 64), or None (no balanced reconstruction)."""
        scene = getattr(self, "scene", None)
        return scene if isinstance(scene, Tensor) else None

    @torch.no_grad()
    def update_scene(self, median: Tensor) -> None:
        """Fold a batch's per-pixel median (1, C, 64, 64) into the running scene image."""
        scene, count = self.get_buffer("scene"), self.get_buffer("scene_updates")
        scene.copy_(median if int(count) == 0 else torch.lerp(scene, median, SCENE_MOMENTUM))
        count.add_(1)

    def generator_parameters(self) -> Iterator[nn.Parameter]:
        """Parameters of G (incl. the context encoder), Q and the transition."""
        for module in (self.generator, self.posterior, self.transition):
            yield from module.parameters()

    def discriminator_parameters(self) -> Iterator[nn.Parameter]:
        """Parameters of D."""
        return self.discriminator.parameters()

    def info_weight(self, epoch: int) -> float:
        """Weight lambda of the information term at ``epoch`` (see ``info_weight``)."""
        return info_weight(self.config, epoch)

    def sample_prior(self, n: int, *, generator: Rng = None) -> Tensor:
        """n states s ~ N(0, I): (n, S)."""
        return standard_normal((n, self.config.s_dim), self._like(), generator)

    def sample_next(self, s: Tensor, n: int, *, generator: Rng = None) -> Tensor:
        """n samples of s' ~ P(s'|s) for every s: (B, S) -> (B, n, S).

        Raises:
            ModelError: ``s`` is not (B, S).
        """
        check_vectors(s, self.config.s_dim, "sample_next(s)")
        return self.transition.rsample(s, n, generator)

    def encode_q(self, o: Tensor) -> Tensor:
        """Mean of Q(s|o): (B, C, 64, 64) -> (B, S). Call in eval mode for single images."""
        check_images(o, self.config.channels, "encode_q(o)")
        return self.posterior(o)[0]

    def generate(
        self,
        s: Tensor,
        s2: Tensor,
        z: Tensor | None = None,
        context: Tensor | None = None,
        *,
        generator: Rng = None,
    ) -> tuple[Tensor, Tensor]:
        """Imagine an observation pair (o, o') for latent states (s, s').

        Args:
            s: (B, S) current latent state.
            s2: (B, S) next latent state.
            z: (B, Z) noise, drawn from N(0, I) when None; with Z = 0 pass None.
            context: (B, C, 64, 64) obstacles image; required iff ``config.context``.
            generator: random source for z.

        Returns:
            (o, o2), each (B, C, 64, 64) in [-1, 1]; composited onto the context in C3IGAN.

        Raises:
            ModelError: wrong shapes, or a context given/missing against ``config.context``.
        """
        c = self.config
        check_vectors(s, c.s_dim, "generate(s)")
        check_vectors(s2, c.s_dim, "generate(s2)")
        if z is None:
            z = standard_normal((s.shape[0], c.z_dim), s, generator)
        check_vectors(z, c.z_dim, "generate(z)")
        if c.context != (context is not None):
            need = "needs a context image" if c.context else "takes no context"
            raise ModelError(f"generate: this model {need} (CIGANConfig.context={c.context})")
        if context is not None:
            check_images(context, c.channels, "generate(context)")
        pair = self.generator(s, s2, z, context)  # (B, 2C, 64, 64)
        if context is not None:
            pair = composite(pair, context)
        o, o2 = pair.split(c.channels, dim=1)  # (B, 2C, 64, 64) -> 2 x (B, C, 64, 64)
        return o, o2

    def discriminate(self, o: Tensor, o2: Tensor) -> Tensor:
        """D's logits that (o, o') is a real transition: 2 x (B, C, 64, 64) -> (B,)."""
        check_images(o, self.config.channels, "discriminate(o)")
        check_images(o2, self.config.channels, "discriminate(o2)")
        return self.discriminator(o, o2)

    def _like(self) -> Tensor:
        return next(self.transition.parameters())


# --- losses --------------------------------------------------------------------------------
def d_loss(model: CIGAN, batch: Batch, *, epoch: int = 0, generator: Rng = None) -> Losses:
    """Discriminator loss on real pairs and freshly generated ones (G is not updated).

    Args:
        model: the CIGAN.
        batch: ``obs``, ``next_obs`` (B, C, 64, 64); ``context`` too in C3IGAN.
        epoch: current epoch (anneals instance noise).
        generator: random source for latents, noise and instance noise.

    Returns:
        ``loss`` (to minimise over D), ``d_real``, ``d_fake``, ``p_real``, ``p_fake``.

    Raises:
        ModelError: the batch lacks a key.
    """
    cfg = model.config
    require(batch, [OBS, NEXT_OBS] + ([CONTEXT] if cfg.context else []), "d_loss")
    real_o, real_o2 = batch[OBS], batch[NEXT_OBS]
    context = batch[CONTEXT] if cfg.context else None
    with torch.no_grad():
        fake_o, fake_o2, _, _ = _imagine(model, real_o.shape[0], context, generator, real_o)
    std = instance_noise_std(cfg, epoch)
    real = model.discriminate(_noisy(real_o, std, generator), _noisy(real_o2, std, generator))
    fake = model.discriminate(_noisy(fake_o, std, generator), _noisy(fake_o2, std, generator))
    real_target = cfg.real_label if cfg.label_smoothing else 1.0
    loss_real = F.binary_cross_entropy_with_logits(real, torch.full_like(real, real_target))
    loss_fake = F.binary_cross_entropy_with_logits(fake, torch.zeros_like(fake))
    return {
        "loss": loss_real + loss_fake,
        "d_real": loss_real.detach(),
        "d_fake": loss_fake.detach(),
        "p_real": torch.sigmoid(real).mean().detach(),
        "p_fake": torch.sigmoid(fake).mean().detach(),
    }


def g_loss(model: CIGAN, batch: Batch, *, epoch: int = 0, generator: Rng = None) -> Losses:
    """Generator + posterior + transition loss: GAN + lambda * info + w_T * transition.

    Args:
        model: the CIGAN.
        batch: ``obs`` (B, C, 64, 64) sets the batch size; ``context`` in C3IGAN.
        epoch: current epoch (sets lambda and the instance noise).
        generator: random source for latents, noise and instance noise.

    Returns:
        ``loss`` (to minimise over G, Q, transition), ``gan`` (non-saturating),
        ``info`` (minus the mutual-information lower bound), ``q_nll`` (-log Q on s and s'),
        ``transition`` (mean of sum |delta| + sum sigma), ``info_weight``, and ``recon``
        (``reconstruction_l1``) when ``recon_weight`` > 0.

    Raises:
        ModelError: the batch lacks a key.
    """
    cfg = model.config
    needs = [OBS] + ([NEXT_OBS] if cfg.recon_weight > 0 else [])
    require(batch, needs + ([CONTEXT] if cfg.context else []), "g_loss")
    context = batch[CONTEXT] if cfg.context else None
    o, o2, s, s2 = _imagine(model, batch[OBS].shape[0], context, generator, batch[OBS])
    std = instance_noise_std(cfg, epoch)
    with frozen(model.discriminator):  # G's step must not leave gradients on D
        fake = model.discriminate(_noisy(o, std, generator), _noisy(o2, std, generator))
    gan = F.binary_cross_entropy_with_logits(fake, torch.ones_like(fake))  # non-saturating

    # Lower bound on I(s, s'; o, o') with Q(s, s'|o, o') = Q(s|o) Q(s'|o'):
    #   I >= E[log Q(s|o) + log Q(s'|o')] + H(s) + H(s'|s),
    # H(s'|s) estimated by -log P(s'|s) at the sampled s' (it depends on the learned sigma).
    log_q = model.posterior.log_prob(o, s) + model.posterior.log_prob(o2, s2)  # (B,)
    zeros = torch.zeros_like(s)  # P(s) = N(0, I): its term is constant, kept for the value
    log_p = _gaussian_log_prob(s, zeros, zeros) + model.transition.log_prob(s, s2)  # (B,)
    info = (log_p - log_q).mean()

    # Locality of the latent dynamics (paper, IV-B): keep |delta| and sigma small.
    delta, sigma = model.transition(s)
    transition = (delta.abs().sum(1) + sigma.sum(1)).mean()

    weight = info_weight(cfg, epoch)
    loss = gan + weight * info + cfg.transition_weight * transition
    out = {
        "gan": gan.detach(),
        "info": info.detach(),
        "q_nll": -log_q.mean().detach(),
        "transition": transition.detach(),
        "info_weight": torch.tensor(weight),
    }
    if cfg.recon_weight > 0:
        recon = reconstruction_l1(model, batch, generator)
        loss = loss + cfg.recon_weight * recon
        out["recon"] = recon.detach()
    return {"loss": loss, **out}


SCENE_MOMENTUM = 0.01
"""Weight of each training batch's median in the running scene image."""
FOREGROUND_THRESHOLD = 0.2
"""A pixel is foreground when it differs from the scene by more than this, summed over C."""


def foreground_l1(pred: Tensor, target: Tensor, scene: Tensor | None,
                  fg_share: float = 0.5) -> Tensor:
    """Per-image L1 per channel: (N, C, 64, 64) x 2 [, (1, C, 64, 64)] -> (N,).

    Without a scene, the plain pixel mean. With one, a weighted mean of two means: over the
    pixels where ``target`` differs from ``scene`` (the objects; weight ``fg_share``) and
    over the others (the static scene; the rest), so that a small object counts as much as
    the table it stands on (``fg_share`` 0.5).
    """
    err = (pred - target).abs().sum(1)  # (N, 64, 64), summed over channels
    c = target.shape[1]
    if scene is None:
        return err.mean(dim=(1, 2)) / c
    fg = ((target - scene).abs().sum(1) > FOREGROUND_THRESHOLD).to(err.dtype)  # (N, 64, 64)
    bg = 1.0 - fg
    n_fg, n_bg = fg.sum(dim=(1, 2)), bg.sum(dim=(1, 2))  # (N,) each
    fg_mean = (err * fg).sum(dim=(1, 2)) / n_fg.clamp(min=1.0)
    bg_mean = (err * bg).sum(dim=(1, 2)) / n_bg.clamp(min=1.0)
    has_fg = (n_fg > 0).to(err.dtype) * fg_share  # an empty part drops
    has_bg = (n_bg > 0).to(err.dtype) * (1.0 - fg_share)
    return (has_fg * fg_mean + has_bg * bg_mean) / ((has_fg + has_bg) * c)


def reconstruction_l1(model: CIGAN, batch: Batch, generator: Rng = None) -> Tensor:
    """L1 between real pairs and G(z, Q(o), Q(o')) with fresh z (``foreground_l1``): a scalar.

    Gradients reach G and Q (and the context encoder); D is not involved. With
    ``recon_balance`` the scene is the batch's per-pixel median, and in train mode the
    model's running scene image moves toward it.

    Raises:
        ModelError: the batch lacks ``obs``/``next_obs`` (or ``context`` in C3IGAN).
    """
    cfg = model.config
    require(batch, [OBS, NEXT_OBS] + ([CONTEXT] if cfg.context else []), "reconstruction_l1")
    real_o, real_o2 = batch[OBS], batch[NEXT_OBS]
    context = batch[CONTEXT] if cfg.context else None
    b = real_o.shape[0]
    real = torch.cat([real_o, real_o2])  # (2B, C, 64, 64)
    mean = model.posterior(real)[0]  # (2B, S)
    o, o2 = model.generate(mean[:b], mean[b:], None, context, generator=generator)
    scene = None
    if cfg.recon_balance:
        scene = real.detach().median(dim=0, keepdim=True).values  # (1, C, 64, 64)
        if model.training and model.scene_image() is not None:
            model.update_scene(scene)
    return foreground_l1(torch.cat([o, o2]), real, scene, cfg.recon_fg_share).mean()


@torch.no_grad()
def recalibrate_batchnorm(model: CIGAN, batches: Iterable[Batch], *,
                          generator: Rng = None) -> int:
    """Re-estimate the BatchNorm running statistics of Q and G on real data; returns the pairs.

    In training every BatchNorm layer normalises with the statistics of its own batch, and G
    sees two kinds of batch: prior samples s ~ N(0, I) and, with ``recon_weight``, Q's means
    of real frames, which lie elsewhere (norm ~0.5 against 3.2 for the small preset). The
    running averages mix both, so in eval mode, which planning uses, G decodes Q's mean of a
    real frame into a blur (small block-wall model: reconstruction error 0.21, no frame with
    one block; after this, 0.02 and every frame; docs/findings.md). Planning only ever decodes
    latents at and between encodings of real frames, so that is where the statistics are
    taken: Q's on the real frames of ``batches`` (o and o'), then G's on
    G(z, Q(o), Q(o')) with Q in eval mode, as cumulative averages (``momentum=None``, as
    ``torch.optim.swa_utils.update_bn``). Weights and other buffers are untouched; the model
    ends in eval mode. Layers of D are left alone (D is not used to plan).

    Args:
        model: the CIGAN.
        batches: training batches with ``obs``/``next_obs`` (and ``context`` for a C3IGAN);
            read twice, so pass a list.
        generator: random source of the noise z.

    Raises:
        ModelError: a batch lacks a key.
    """
    batches = list(batches)
    cfg = model.config
    keys = [OBS, NEXT_OBS] + ([CONTEXT] if cfg.context else [])
    for batch in batches:
        require(batch, keys, "recalibrate_batchnorm")
    model.eval()
    pairs = 0
    for part in (model.posterior, model.generator):
        layers = [m for m in part.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
        saved = [m.momentum for m in layers]
        for m in layers:
            m.reset_running_stats()
            m.momentum = None  # cumulative average over the batches
            m.train()
        for batch in batches:
            o, o2 = batch[OBS], batch[NEXT_OBS]
            if part is model.posterior:
                model.posterior(torch.cat([o, o2]))
            else:
                ctx = batch[CONTEXT] if cfg.context else None
                model.generate(model.encode_q(o), model.encode_q(o2), None, ctx,
                               generator=generator)
            pairs += o.shape[0] if part is model.posterior else 0
        for m, momentum in zip(layers, saved, strict=True):
            m.momentum = momentum
            m.eval()
    return pairs


def _imagine(
    model: CIGAN, n: int, context: Tensor | None, generator: Rng, real: Tensor | None = None
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    # s ~ P(s), s' ~ P(s'|s) reparametrised (the transition learns through G and Q). With
    # interp_fraction > 0, that share of the rows starts instead between the encodings of
    # two real frames (see CIGANConfig.interp_fraction).
    s = model.sample_prior(n, generator=generator)  # (B, S)
    m = round(model.config.interp_fraction * n) if real is not None else 0
    if m > 0 and real is not None:
        s[:m] = _between_real(model, real, m, generator)  # s is a fresh draw: write in place
    s2 = model.transition.rsample(s, 1, generator)[:, 0]  # (B, 1, S) -> (B, S)
    o, o2 = model.generate(s, s2, None, context, generator=generator)
    return o, o2, s, s2


def _between_real(model: CIGAN, real: Tensor, m: int, generator: Rng) -> Tensor:
    """m latents on the segments between Q's means of random pairs of real frames: (m, S)."""
    with torch.no_grad():
        mean = model.posterior(real)[0]  # (B, S)
    b = real.shape[0]
    i = torch.randint(b, (m,), generator=generator, device=real.device)
    j = torch.randint(b, (m,), generator=generator, device=real.device)
    w = torch.rand(m, 1, generator=generator, device=real.device)  # (m, 1) in [0, 1)
    return mean[i] + w * (mean[j] - mean[i])


def _noisy(x: Tensor, std: float, generator: Rng) -> Tensor:
    return x + std * standard_normal(x.shape, x, generator) if std > 0 else x
