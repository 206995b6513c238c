"""Q network for the batch-RL baseline: fitted Q-iteration (paper, V-A).

Q(state, goal, action) on a vector state (true block positions, or a VAE embedding of the
image); continuous actions, so the Bellman max is taken over uniformly sampled actions, as
in QT-Opt. One goal-conditioned network; the paper retrains it per evaluation goal.

Shape legend:
    B batch, S state size, Gd goal size, A continuous action size, K discrete choices
    (which block; 0 = none), N sampled actions per state.
    state     (B, S)
    goal      (B, Gd)
    action    (B, A)       env units, inside [action_low, action_high]
    choice    (B,) int64   discrete action part (only when K > 0)
    q         (B,)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from vpa.config import Config, bounded
from vpa.errors import ModelError
from vpa.models.common import (
    ACTION,
    ACTION_CHOICE,
    DONE,
    GOAL,
    NEXT_STATE,
    REWARD,
    STATE,
    TARGET,
    Batch,
    Losses,
    Rng,
    check_range,
    check_vectors,
    mlp,
    require,
)


# --- blocks --------------------------------------------------------------------------------
class MaxQ(NamedTuple):
    """The best sampled action per state and its value."""

    value: Tensor
    """(B,) max over the sampled actions of Q."""
    action: Tensor
    """(B, A) the maximising continuous action."""
    choice: Tensor | None
    """(B,) int64 the maximising discrete choice, or None without choices."""


# --- config --------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class QNetConfig(Config):
    """Sizes, action range and backup settings of the Q network (not sized in the paper).

    Attributes:
        state_dim: S: state size (two-block positions: 4; or the VAE latent size).
        goal_dim: Gd: goal size (same space as the state).
        action_dim: A: continuous action size (a block displacement: 2).
        n_choices: K: discrete action choices (two-block: 2, which block), one-hot into Q; 0
            = none.
        hidden: Hidden widths of the MLP.
        action_low: Lower bound of each continuous action entry, env units.
        action_high: Upper bound of each continuous action entry, env units.
        discount: gamma of the Bellman backup.
        n_action_samples: Actions sampled uniformly per state to approximate the max in the
            backup.
    """

    state_dim: int = bounded(4, ge=1)
    goal_dim: int = bounded(4, ge=1)
    action_dim: int = bounded(2, ge=1)
    n_choices: int = bounded(0, ge=0)
    hidden: tuple[int, ...] = bounded((256, 256), ge=1)
    action_low: tuple[float, ...] = (-1.0, -1.0)
    action_high: tuple[float, ...] = (1.0, 1.0)
    discount: float = bounded(0.9, ge=0.0, lt=1.0)
    n_action_samples: int = bounded(100, ge=1)

    def problems(self) -> list[str]:
        """Cross-field problems (each field's bounds are checked by the base)."""
        found = ["n_choices must be 0 (none) or >= 2, got 1"] if self.n_choices == 1 else []
        return found + check_range(self.action_low, self.action_high, self.action_dim)


PRESETS: dict[str, QNetConfig] = {
    "debug": QNetConfig(hidden=(16,), n_action_samples=8),
    "small": QNetConfig(hidden=(128, 128)),
    "paper": QNetConfig(),
}
QNetConfig.PRESET_TABLE = PRESETS


# --- model ---------------------------------------------------------------------------------
class QNetwork(nn.Module):
    """Q(state, goal, action [, choice]) -> value."""

    def __init__(self, config: QNetConfig):
        super().__init__()
        self.config = config
        c = config
        self.net = mlp(c.state_dim + c.goal_dim + c.action_dim + c.n_choices, c.hidden, 1)

    def forward(
        self, state: Tensor, goal: Tensor, action: Tensor, choice: Tensor | None = None
    ) -> Tensor:
        """Q values (B,) for (B, S), (B, Gd), (B, A) and, with choices, (B,) int64.

        Raises:
            ModelError: wrong shapes, or a choice given/missing against ``n_choices``.
        """
        c = self.config
        check_vectors(state, c.state_dim, "qnet(state)")
        check_vectors(goal, c.goal_dim, "qnet(goal)")
        check_vectors(action, c.action_dim, "qnet(action)")
        parts = [state, goal, action]
        if (choice is None) != (c.n_choices == 0):
            raise ModelError(
                f"qnet: n_choices={c.n_choices}, so a choice must be given iff it is > 0"
            )
        if choice is not None:
            parts.append(F.one_hot(choice.long(), c.n_choices).to(state.dtype))  # (B, K)
        return self.net(torch.cat(parts, dim=1)).squeeze(1)  # (B, S+Gd+A[+K]) -> (B, 1) -> (B,)

    def max_q(
        self,
        state: Tensor,
        goal: Tensor,
        n_samples: int | None = None,
        action_low: Sequence[float] | Tensor | None = None,
        action_high: Sequence[float] | Tensor | None = None,
        rng: Rng = None,
    ) -> MaxQ:
        """Max of Q over actions sampled uniformly in [action_low, action_high] (and choices).

        Args:
            state: (B, S).
            goal: (B, Gd).
            n_samples: N actions per state; default ``config.n_action_samples``.
            action_low: (A,) lower bounds; default ``config.action_low``.
            action_high: (A,) upper bounds; default ``config.action_high``.
            rng: random source on the state's device.

        Returns:
            The max value (B,), its action (B, A) and choice (B,) or None.

        Raises:
            ModelError: wrong shapes or bounds.
        """
        c = self.config
        n = c.n_action_samples if n_samples is None else n_samples
        if n < 1:
            raise ModelError(f"max_q: n_samples must be >= 1, got {n}")
        low = torch.as_tensor(
            c.action_low if action_low is None else action_low,
            dtype=state.dtype,
            device=state.device,
        )
        high = torch.as_tensor(
            c.action_high if action_high is None else action_high,
            dtype=state.dtype,
            device=state.device,
        )
        if low.shape != (c.action_dim,) or high.shape != (c.action_dim,):
            got = f"{tuple(low.shape)} and {tuple(high.shape)}"
            raise ModelError(f"max_q: action_low/high need {c.action_dim} entries, got {got}")
        b = state.shape[0]
        u = torch.rand(b, n, c.action_dim, generator=rng, device=state.device, dtype=state.dtype)
        actions = low + (high - low) * u  # (B, N, A)
        choices = None
        if c.n_choices:
            choices = torch.randint(
                c.n_choices, (b, n), generator=rng, device=state.device
            )  # (B, N)

        def tile(x: Tensor) -> Tensor:
            return x.unsqueeze(1).expand(b, n, x.shape[1]).reshape(b * n, x.shape[1])  # (B*N, ·)

        q = self(
            tile(state), tile(goal), actions.reshape(b * n, c.action_dim),  # (B*N, A)
            choices.reshape(b * n) if choices is not None else None,  # (B*N,)
        ).view(b, n)  # (B*N,) -> (B, N)  # fmt: skip
        value, best = q.max(dim=1)  # (B,), (B,)
        rows = torch.arange(b, device=state.device)
        return MaxQ(
            value, actions[rows, best], choices[rows, best] if choices is not None else None
        )


# --- losses --------------------------------------------------------------------------------
def bellman_target(target_model: QNetwork, batch: Batch, *, rng: Rng = None) -> Tensor:
    """r + gamma * (1 - done) * max_a' Q_k(s', g, a') with the previous iterate Q_k.

    Args:
        target_model: Q_k, the network of the previous fitted-Q iteration.
        batch: ``reward`` (B,), ``next_state`` (B, S), ``goal`` (B, Gd); ``done`` (B,) optional.
        rng: random source for the sampled actions.

    Returns:
        Targets (B,), without gradient.

    Raises:
        ModelError: the batch lacks a key.
    """
    require(batch, [REWARD, NEXT_STATE, GOAL], "bellman_target")
    with torch.no_grad():
        best = target_model.max_q(batch[NEXT_STATE], batch[GOAL], rng=rng).value  # (B,)
        done = batch[DONE].to(best.dtype) if DONE in batch else torch.zeros_like(best)
        return batch[REWARD].to(best.dtype) + target_model.config.discount * (1.0 - done) * best


def losses(
    model: QNetwork, batch: Batch, *, target_model: QNetwork | None = None, rng: Rng = None
) -> Losses:
    """Squared Bellman error of Q(s, g, a) against a fitted-Q target.

    Args:
        model: the network being fitted (Q_{k+1}).
        batch: ``state``, ``goal``, ``action`` (and ``action_choice`` with choices); either
            ``target`` (B,) precomputed, or what ``bellman_target`` reads.
        target_model: Q_k for the target when ``target`` is absent; default a no-grad pass
            of ``model`` itself.
        rng: random source for the sampled actions.

    Returns:
        ``loss`` (to minimise), ``q_mean``, ``target_mean``.

    Raises:
        ModelError: the batch lacks a key.
    """
    keys = [STATE, GOAL, ACTION] + ([ACTION_CHOICE] if model.config.n_choices else [])
    require(batch, keys, "qnet losses")
    target = (
        batch[TARGET] if TARGET in batch else bellman_target(target_model or model, batch, rng=rng)
    )
    q = model(
        batch[STATE],
        batch[GOAL],
        batch[ACTION],
        batch.get(ACTION_CHOICE) if model.config.n_choices else None,
    )
    loss = F.mse_loss(q, target.to(q.dtype))
    return {"loss": loss, "q_mean": q.mean().detach(), "target_mean": target.mean().detach()}
