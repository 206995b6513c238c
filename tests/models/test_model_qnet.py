"""Q network: shapes, sampled max over actions, Bellman targets, training, I/O."""

from __future__ import annotations

import io

import pytest
import torch

from vpa.errors import ModelError
from vpa.models.qnet import QNetConfig, QNetwork, bellman_target, losses

B = 16


def make(**overrides: object) -> QNetwork:
    torch.manual_seed(0)
    return QNetwork(QNetConfig.preset("debug", **overrides))


def vectors(seed: int, dim: int) -> torch.Tensor:
    return torch.randn(B, dim, generator=torch.Generator().manual_seed(seed))


def test_forward_shape_and_choice_rules() -> None:
    model = make()
    assert model(vectors(1, 4), vectors(2, 4), vectors(3, 2)).shape == (B,)
    two = make(n_choices=2)
    assert two(
        vectors(1, 4), vectors(2, 4), vectors(3, 2), torch.zeros(B, dtype=torch.long)
    ).shape == (B,)
    with pytest.raises(ModelError, match="n_choices=2"):
        two(vectors(1, 4), vectors(2, 4), vectors(3, 2))
    with pytest.raises(ModelError, match=r"qnet\(action\): expected shape \(B, 2\)"):
        model(vectors(1, 4), vectors(2, 4), vectors(3, 3))


def test_max_q_samples_inside_the_range_and_is_consistent() -> None:
    model = make(n_choices=3)
    s, g = vectors(1, 4), vectors(2, 4)
    best = model.max_q(s, g, 50, (-0.5, 0.0), (0.5, 2.0), torch.Generator().manual_seed(0))
    assert best.value.shape == (B,) and best.action.shape == (B, 2)
    assert bool((best.action[:, 0].abs() <= 0.5).all())
    assert bool(((best.action[:, 1] >= 0) & (best.action[:, 1] <= 2)).all())
    assert best.choice is not None and set(best.choice.tolist()) <= {0, 1, 2}
    assert torch.allclose(best.value, model(s, g, best.action, best.choice))
    again = model.max_q(s, g, 50, (-0.5, 0.0), (0.5, 2.0), torch.Generator().manual_seed(0))
    assert torch.equal(best.action, again.action)


def test_max_q_finds_the_best_corner_of_a_linear_q() -> None:
    model = make(hidden=())  # one linear layer: Q = w . [s, g, a] + b
    with torch.no_grad():
        layer = model.net[0]
        assert isinstance(layer, torch.nn.Linear)
        layer.weight.zero_()
        layer.weight[0, 8:] = torch.tensor([1.0, -1.0])  # prefer a0 high, a1 low
    best = model.max_q(vectors(1, 4), vectors(2, 4), 400, rng=torch.Generator().manual_seed(0))
    assert bool((best.action[:, 0] > 0.8).all()) and bool((best.action[:, 1] < -0.8).all())
    # Two samples per state land far from the corner: the max must grow with the sample count.
    few = model.max_q(vectors(1, 4), vectors(2, 4), 2, rng=torch.Generator().manual_seed(0))
    assert bool((best.value >= few.value - 1e-6).all())


def test_bellman_target_uses_reward_done_and_discount() -> None:
    model = make(discount=0.5)
    batch = {"reward": torch.ones(B), "next_state": vectors(1, 4), "goal": vectors(2, 4),
             "done": torch.ones(B)}  # fmt: skip
    assert torch.equal(bellman_target(model, batch), torch.ones(B))
    batch["done"] = torch.zeros(B)
    rng = torch.Generator().manual_seed(0)
    target = bellman_target(model, batch, rng=rng)
    best = model.max_q(batch["next_state"], batch["goal"], rng=torch.Generator().manual_seed(0))
    assert torch.allclose(target, 1.0 + 0.5 * best.value)
    with pytest.raises(ModelError, match=r"bellman_target: batch lacks \['reward'\]"):
        bellman_target(model, {"next_state": vectors(1, 4), "goal": vectors(2, 4)})


def test_fitted_q_loss_finite_and_decreases() -> None:
    model = make(hidden=(32, 32))
    batch = {"state": vectors(1, 4), "goal": vectors(2, 4), "action": vectors(3, 2).clamp(-1, 1),
             "target": vectors(4, 1)[:, 0]}  # fmt: skip
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    seen = []
    for _ in range(30):
        out = losses(model, batch)
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        seen.append(out["loss"].item())
    assert seen[-1] < 0.5 * seen[0]
    del batch["target"]
    batch.update(reward=torch.zeros(B), next_state=vectors(5, 4))
    bootstrapped = losses(model, batch, target_model=make(hidden=(32, 32)))
    assert all(bool(torch.isfinite(v)) for v in bootstrapped.values())


def test_state_dict_round_trip_gives_identical_outputs() -> None:
    model = make(n_choices=2)
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    buf.seek(0)
    fresh = QNetwork(QNetConfig.from_dict(model.config.to_dict()))
    fresh.load_state_dict(torch.load(buf, weights_only=True))
    args = (vectors(1, 4), vectors(2, 4), vectors(3, 2), torch.ones(B, dtype=torch.long))
    assert torch.equal(model(*args), fresh(*args))
