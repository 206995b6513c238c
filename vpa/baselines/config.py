"""The batch-RL baseline's fitting schedule: plain data, importable without torch.

    FQIConfig.preset("debug")                       # seconds; "small", "paper"
    FQIConfig.preset("small").replace(iterations=20)
"""

from __future__ import annotations

from dataclasses import dataclass

from vpa.config import Config, Preset, bounded


@dataclass(frozen=True)
class FQIConfig(Config):
    """Fitted Q-iteration: network size, iterations, optimiser (the paper gives no numbers).

    Attributes:
        net_preset: the Q network's size preset (:mod:`vpa.models.qnet`: ``debug``,
            ``small``, ``paper``).
        hidden: hidden widths replacing the preset's (empty: the preset's).
        iterations: fitted-Q iterations (Q_{k+1} fitted to the backup of Q_k); the first
            one fits the reward alone (Q_0 = 0).
        steps_per_iteration: gradient steps fitting one iterate (a batch each).
        batch_size: transitions per step.
        lr: Adam learning rate.
        discount: gamma of the backup.
        n_action_samples: actions sampled per next state for the max in the backup.
        n_act_samples: actions sampled per step by the greedy policy.
        seed: seeds the network, the batches and the sampled actions (and the data subset).
        threads: torch CPU threads while fitting (0: leave torch's setting).
    """

    net_preset: Preset = Preset.SMALL
    hidden: tuple[int, ...] = bounded((64, 64), ge=1)
    iterations: int = bounded(8, ge=1)
    steps_per_iteration: int = bounded(100, ge=1)
    batch_size: int = bounded(128, ge=1)
    lr: float = bounded(1e-3, gt=0.0)
    discount: float = bounded(0.9, ge=0.0, lt=1.0)
    n_action_samples: int = bounded(16, ge=1)
    n_act_samples: int = bounded(1000, ge=1)
    seed: int = bounded(0, ge=0)
    threads: int = bounded(0, ge=0)


FQIConfig.PRESET_TABLE = {
    "debug": FQIConfig(net_preset=Preset.DEBUG, hidden=(), iterations=2, steps_per_iteration=5,
                       batch_size=16, n_action_samples=4, n_act_samples=16),
    "small": FQIConfig(),
    "paper": FQIConfig(net_preset=Preset.PAPER, hidden=(), iterations=20, steps_per_iteration=300,
                       batch_size=256, n_action_samples=100),
}
