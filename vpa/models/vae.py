"""Convolutional VAE: the image embedding of the batch-RL baseline (paper, V-A).

Fitted Q-iteration on images runs on the VAE mean, with a reward from latent distances
(Nair et al. 2018, "visual RL with imagined goals"), the VAE trained on all observations.

Shape legend:
    B batch, C image channels, W base width, L latent size.
    o         (B, C, 64, 64)  an observation in [-1, 1]
    mean      (B, L)          mean of q(e|o): the embedding
    log_var   (B, L)          log variance of q(e|o)
    recon     (B, C, 64, 64)  decoder output in [-1, 1]

Likelihood: Gaussian with fixed variance 1/2, i.e. the reconstruction term is the squared
error summed over pixels; ``beta`` weighs the KL term (beta = 1: the ELBO).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

from torch import Tensor, nn

from vpa.config import Config, bounded
from vpa.models.common import (
    OBS,
    Batch,
    Losses,
    Rng,
    check_images,
    check_vectors,
    down_stack,
    require,
    standard_normal,
    up_stack,
    widths,
)


# --- blocks --------------------------------------------------------------------------------
class VAEOutput(NamedTuple):
    """One pass through the VAE."""

    recon: Tensor
    """(B, C, 64, 64) reconstruction of a sampled latent."""
    mean: Tensor
    """(B, L) mean of q(e|o)."""
    log_var: Tensor
    """(B, L) log variance of q(e|o)."""


# --- config --------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class VAEConfig(Config):
    """Sizes and KL weight of the VAE (the paper gives no sizes; ``paper`` is DCGAN-sized).

    Attributes:
        channels: C: image channels (3 block domains, 1 rope).
        width: W: encoder filters (W, 2W, 4W, 8W), decoder the reverse.
        latent_dim: L: embedding size.
        beta: Weight of the KL term (1: the ELBO).
    """

    channels: int = bounded(3, ge=1)
    width: int = bounded(64, ge=1)
    latent_dim: int = bounded(32, ge=1)
    beta: float = bounded(1.0, ge=0.0)


PRESETS: dict[str, VAEConfig] = {
    "debug": VAEConfig(width=4, latent_dim=4),
    "small": VAEConfig(width=16, latent_dim=16),
    "paper": VAEConfig(),
}
VAEConfig.PRESET_TABLE = PRESETS


# --- model ---------------------------------------------------------------------------------
class VAE(nn.Module):
    """q(e|o) a diagonal Gaussian from a conv stack; p(o|e) a DCGAN decoder."""

    def __init__(self, config: VAEConfig):
        super().__init__()
        self.config = config
        c = config
        self.encoder = nn.Sequential(
            down_stack(c.channels, widths(c.width)),  # (B, C, 64, 64) -> (B, 8W, 4, 4)
            nn.Flatten(),  # (B, 8W * 16)
            nn.Linear(8 * c.width * 16, 2 * c.latent_dim),  # (B, 2L)
        )
        self.decoder = up_stack(c.latent_dim, widths(c.width)[::-1], c.channels)

    def encode(self, o: Tensor) -> tuple[Tensor, Tensor]:
        """(mean, log_var) of q(e|o), each (B, L).

        Raises:
            ModelError: ``o`` is not (B, C, 64, 64).
        """
        check_images(o, self.config.channels, "vae.encode(o)")
        mean, log_var = self.encoder(o).chunk(2, dim=1)  # (B, 2L) -> 2 x (B, L)
        return mean, log_var.clamp(-10.0, 10.0)

    def embed(self, o: Tensor) -> Tensor:
        """The embedding used as RL state: the mean of q(e|o), (B, C, 64, 64) -> (B, L)."""
        return self.encode(o)[0]

    def decode(self, e: Tensor) -> Tensor:
        """Decode latents (B, L) -> images (B, C, 64, 64) in [-1, 1].

        Raises:
            ModelError: ``e`` is not (B, L).
        """
        check_vectors(e, self.config.latent_dim, "vae.decode(e)")
        return self.decoder(e[:, :, None, None])  # (B, L) -> (B, L, 1, 1) -> (B, C, 64, 64)

    def forward(self, o: Tensor, *, generator: Rng = None) -> VAEOutput:
        """Encode, sample with the reparametrisation trick, decode."""
        mean, log_var = self.encode(o)
        e = mean + (0.5 * log_var).exp() * standard_normal(mean.shape, mean, generator)  # (B, L)
        return VAEOutput(self.decode(e), mean, log_var)


# --- losses --------------------------------------------------------------------------------
def losses(model: VAE, batch: Batch, *, generator: Rng = None) -> Losses:
    """Negative beta-ELBO per image: squared error summed over pixels + beta * KL.

    Args:
        model: the VAE.
        batch: ``obs`` (B, C, 64, 64).
        generator: random source for the reparametrised sample.

    Returns:
        ``loss`` (to minimise), ``recon``, ``kl`` (each a mean over the batch).

    Raises:
        ModelError: the batch lacks ``obs``.
    """
    require(batch, [OBS], "vae losses")
    o = batch[OBS]
    out = model(o, generator=generator)
    recon = (out.recon - o).pow(2).flatten(1).sum(1).mean()  # (B, C*64*64) -> (B,) -> ()
    kl = (0.5 * (out.mean.pow(2) + out.log_var.exp() - 1.0 - out.log_var)).sum(1).mean()
    return {"loss": recon + model.config.beta * kl, "recon": recon.detach(), "kl": kl.detach()}
