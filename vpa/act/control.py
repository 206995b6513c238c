"""The inverse model as a tracking controller: u = M(o_t, o_target) (paper, III-C).

The inverse model predicts the continuous action parts (and, for two-block, a discrete
choice: which block). :class:`InverseController` assembles them into the environment's action
vector in ``env.action_names`` order: the choice column (``block``) takes the predicted index,
the other columns take the continuous outputs in order (``dx_m``, ``dy_m``), as the trainer
split them (:data:`vpa.train.batches.CHOICE_COLUMN` is ``action_`` + :data:`CHOICE_NAME`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from vpa.errors import ModelError
from vpa.images import to_tensor
from vpa.models.inverse import InverseModel

CHOICE_NAME = "block"


class InverseController:
    """Actions toward a target image from the current observation.

    Args:
        model: the inverse model (eval mode).
        action_names: the environment's action columns.

    Raises:
        ModelError: the model's outputs do not fit the environment's action.
    """

    def __init__(self, model: InverseModel, action_names: Sequence[str]) -> None:
        self.model = model.eval()
        self.action_names = tuple(action_names)
        has_choice = CHOICE_NAME in self.action_names
        n_cont = len(self.action_names) - int(has_choice)
        cfg = model.config
        if cfg.action_dim != n_cont or has_choice != (cfg.n_choices >= 2):
            raise ModelError(
                f"the inverse model predicts {cfg.action_dim} continuous value(s) and "
                f"{cfg.n_choices} choices, the environment's action is {self.action_names}; "
                "use an inverse model trained on this domain")
        self.device = next(model.parameters()).device

    @property
    def channels(self) -> int:
        """Image channels the model reads."""
        return self.model.config.channels

    def act(self, observation: np.ndarray, target: np.ndarray) -> np.ndarray:
        """The environment action taking ``observation`` toward ``target`` (uint8 images)."""
        o = to_tensor(observation, self.device)  # (1, C, 64, 64)
        o2 = to_tensor(target, self.device)
        with torch.no_grad():
            action, choice = self.model.act(o, o2)
        cont = iter(action[0].cpu().numpy().astype(np.float64).tolist())
        out = []
        for name in self.action_names:
            if name == CHOICE_NAME:
                out.append(float(choice[0]) if choice is not None else 0.0)
            else:
                out.append(next(cont))
        return np.asarray(out, dtype=np.float64)
