"""Inverse dynamics model M(o, o') -> action, read from the difference image o' - o.

Shape legend:
    B batch, C image channels, W base width, F feature size (40 in the paper), A continuous
    action size (sum of the head sizes), K discrete choices (which block; 0 = none).
    o, o2     (B, C, 64, 64)  observation and the one to reach
    diff      (B, C, 64, 64)  o2 - o, in [-2, 2] (the paper found it generalises better to
                              generated plans than the pair itself)
    features  (B, F)          sigmoid features after the conv stack
    action    (B, A)          continuous action in env units, inside [action_low, action_high]
    logits    (B, K)          which-block logits (two-block domain)

Architecture (appendix, table IV): four 4x4 stride-2 convolutions (64, 128, 256, 512 filters,
LeakyReLU, dropout 0.5), a 4x4 convolution to 40 features with sigmoid, then one head per
action part. Heads are autoregressive as in Nair et al.: head k reads the features and the
outputs of heads < k, hence the table's 40- and 42-wide hidden layers for the rope's grasp
and drop points. Every head ends in tanh, scaled to the action range.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from vpa.config import Config, bounded
from vpa.models.common import (
    ACTION,
    ACTION_CHOICE,
    NEXT_OBS,
    OBS,
    Batch,
    Losses,
    check_images,
    check_range,
    check_vectors,
    down_stack,
    require,
    widths,
)


# --- blocks --------------------------------------------------------------------------------
class ActionHead(nn.Module):
    """Linear -> tanh -> linear: (B, in) -> (B, out) unbounded pre-tanh action part."""

    def __init__(self, in_features: int, out_features: int):
        super().__init__()
        self.hidden = nn.Linear(in_features, in_features)
        self.out = nn.Linear(in_features, out_features)

    def forward(self, x: Tensor) -> Tensor:
        """(B, in) -> (B, out)."""
        return self.out(torch.tanh(self.hidden(x)))


class InverseOutput(NamedTuple):
    """What the inverse model predicts for a batch of pairs."""

    action: Tensor
    """(B, A) continuous action in env units, inside [action_low, action_high]."""
    normalised: Tensor
    """(B, A) the same in (-1, 1): the quantity the loss compares."""
    choice_logits: Tensor | None
    """(B, K) which-block logits, or None when the config has no discrete choice."""


# --- config --------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class InverseConfig(Config):
    """Sizes, action layout and range of an inverse model. Defaults: appendix table IV (rope).

    Attributes:
        channels: C: image channels (3 block domains, 1 rope).
        width: W: conv filters (W, 2W, 4W, 8W); 64 in the paper.
        feature_dim: F: sigmoid features feeding the heads (40 in the paper).
        dropout: Dropout after every conv layer (0.5 in the paper).
        head_dims: Continuous action parts, one head each: rope (2, 2) grasp xy, drop xy;
            blocks (2,).
        autoregressive: Head k also reads the outputs of heads < k (Nair et al.; the table's
            42-wide layer).
        n_choices: K: discrete choices predicted by a logit head (two-block: 2, which
            block); 0 = none.
        action_low: Lower bound of each continuous action entry, env units (A entries).
        action_high: Upper bound of each continuous action entry, env units (A entries).
        choice_weight: Weight of the cross-entropy on the discrete choice beside the MSE.
    """

    channels: int = bounded(1, ge=1)
    width: int = bounded(64, ge=1)
    feature_dim: int = bounded(40, ge=1)
    dropout: float = bounded(0.5, ge=0.0, lt=1.0)
    head_dims: tuple[int, ...] = bounded((2, 2), ge=1)
    autoregressive: bool = True
    n_choices: int = bounded(0, ge=0)
    action_low: tuple[float, ...] = (-1.0, -1.0, -1.0, -1.0)
    action_high: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    choice_weight: float = 1.0

    @property
    def action_dim(self) -> int:
        """A: size of the continuous action."""
        return sum(self.head_dims)

    def problems(self) -> list[str]:
        """Cross-field problems (each field's bounds are checked by the base)."""
        found = []
        if not self.head_dims:
            found.append("head_dims must list at least one action part, got ()")
        if self.n_choices == 1:
            found.append("n_choices must be 0 (none) or >= 2, got 1")
        return found + check_range(self.action_low, self.action_high, self.action_dim)


PRESETS: dict[str, InverseConfig] = {
    "debug": InverseConfig(width=4, feature_dim=8),
    # Dropout 0.1: at 16 filters the paper's 0.5 (for 64 filters) learned far slower
    # (two-block, 60 s on one thread: RMSE 0.082 vs 0.036; predicting the mean gives 0.089).
    "small": InverseConfig(width=16, feature_dim=40, dropout=0.1),
    "paper": InverseConfig(),
}
InverseConfig.PRESET_TABLE = PRESETS


# --- model ---------------------------------------------------------------------------------
class InverseModel(nn.Module):
    """M(o, o') -> action, bounded to the configured action range."""

    mid: Tensor  # (A,) centre of the action range
    half_range: Tensor  # (A,) half its width

    def __init__(self, config: InverseConfig):
        super().__init__()
        self.config = config
        c = config
        self.trunk = nn.Sequential(
            down_stack(
                c.channels, widths(c.width), batchnorm=False, dropout=c.dropout, dcgan_init=False
            ),  # (B, 8W, 4, 4)
            nn.Conv2d(8 * c.width, c.feature_dim, 4),  # (B, F, 1, 1)
            nn.Flatten(),  # (B, F)
            nn.Sigmoid(),
        )
        # He initialisation for LeakyReLU(0.2). PyTorch's default shrinks the signal ~3x per
        # layer; the difference image is mostly zeros, so after five unnormalised layers every
        # feature sat at 0.5 +- 0.01 and training stayed at "predict the mean action" for
        # hundreds of steps (two-block: for all of 1000).
        for layer in self.trunk.modules():
            if isinstance(layer, nn.Conv2d):
                nn.init.kaiming_normal_(layer.weight, a=0.2, nonlinearity="leaky_relu")
                nn.init.zeros_(layer.bias)  # type: ignore[arg-type]
        heads, seen = [], 0
        for dim in c.head_dims:
            heads.append(ActionHead(c.feature_dim + (seen if c.autoregressive else 0), dim))
            seen += dim
        self.heads = nn.ModuleList(heads)
        self.choice = nn.Linear(c.feature_dim, c.n_choices) if c.n_choices else None
        low = torch.tensor(c.action_low, dtype=torch.float32)
        high = torch.tensor(c.action_high, dtype=torch.float32)
        # Derived from the config, so not saved in the state dict.
        self.register_buffer("mid", (high + low) / 2, persistent=False)
        self.register_buffer("half_range", (high - low) / 2, persistent=False)

    def forward(self, o: Tensor, o2: Tensor) -> InverseOutput:
        """Predict the action taking o to o2.

        Args:
            o: (B, C, 64, 64) current observation.
            o2: (B, C, 64, 64) observation to reach (the next plan waypoint).

        Returns:
            The bounded action, its normalised form and the choice logits.

        Raises:
            ModelError: wrong shapes.
        """
        check_images(o, self.config.channels, "inverse(o)")
        check_images(o2, self.config.channels, "inverse(o2)")
        features = self.trunk(o2 - o)  # (B, C, 64, 64) -> (B, F)
        parts: list[Tensor] = []
        for head in self.heads:
            inp = torch.cat([features, *parts], dim=1) if self.config.autoregressive else features
            parts.append(torch.tanh(head(inp)))  # (B, dim_k) in (-1, 1)
        normalised = torch.cat(parts, dim=1)  # (B, A)
        logits = self.choice(features) if self.choice is not None else None  # (B, K)
        return InverseOutput(self.denormalise(normalised), normalised, logits)

    def normalise(self, action: Tensor) -> Tensor:
        """Map env-unit actions (B, A) to [-1, 1] over the configured range."""
        return (action - self.mid) / self.half_range

    def denormalise(self, normalised: Tensor) -> Tensor:
        """Map (B, A) in [-1, 1] to env units."""
        return self.mid + normalised * self.half_range

    def act(self, o: Tensor, o2: Tensor) -> tuple[Tensor, Tensor | None]:
        """Action to take (eval mode, no gradient): (action (B, A), choice (B,) or None)."""
        with torch.no_grad():
            out = self(o, o2)
        choice = out.choice_logits.argmax(1) if out.choice_logits is not None else None
        return out.action, choice


# --- losses --------------------------------------------------------------------------------
def losses(model: InverseModel, batch: Batch) -> Losses:
    """MSE on the normalised continuous action (+ weighted CE on the discrete choice).

    Args:
        model: the inverse model.
        batch: ``obs``, ``next_obs`` (B, C, 64, 64); ``action`` (B, A) in env units;
            ``action_choice`` (B,) int64 when the config has ``n_choices``.

    Returns:
        ``loss`` (to minimise), ``mse``, and ``ce`` and ``choice_accuracy`` with choices.

    Raises:
        ModelError: the batch lacks a key.
    """
    keys = [OBS, NEXT_OBS, ACTION] + ([ACTION_CHOICE] if model.config.n_choices else [])
    require(batch, keys, "inverse losses")
    check_vectors(batch[ACTION], model.config.action_dim, "inverse losses: batch['action']")
    out = model(batch[OBS], batch[NEXT_OBS])
    mse = F.mse_loss(out.normalised, model.normalise(batch[ACTION]))
    result = {"loss": mse, "mse": mse.detach()}
    if out.choice_logits is not None:
        target = batch[ACTION_CHOICE].long()
        ce = F.cross_entropy(out.choice_logits, target)
        result["loss"] = mse + model.config.choice_weight * ce
        result["ce"] = ce.detach()
        result["choice_accuracy"] = (out.choice_logits.argmax(1) == target).float().mean()
    return result
