"""Latent A*: hops inside the sampling radius, the goal radius, pruning, budgets."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from support.plan_kit import DOMAIN, Kit, scene_images

from vpa.errors import PlanError
from vpa.models.cigan import CIGAN
from vpa.models.registry import make_model
from vpa.plan import AStarConfig, EncodeConfig, PlanConfig, Planner
from vpa.plan.astar import sample_successors, search


def _goal_near(g: CIGAN, start: torch.Tensor, hops: float) -> torch.Tensor:
    """A goal about ``hops`` typical transition lengths away from ``start``."""
    with torch.no_grad():
        delta, std = g.transition(start[None])
    direction = torch.ones_like(start) / start.numel() ** 0.5
    return start + hops * float(std.norm() + delta.norm()) * direction


def test_every_hop_is_within_the_sampling_radius(kit: Kit) -> None:
    g = kit.load_cigan()
    start = torch.zeros(g.config.s_dim)
    goal = _goal_near(g, start, 6.0)
    cfg = AStarConfig(goal_radius=0.5, max_nodes=400, max_seconds=20.0)
    res = search(g, start, goal, cfg, generator=torch.Generator().manual_seed(0))
    path = torch.as_tensor(res.latents)
    assert torch.equal(path[0], start) and torch.equal(path[-1], goal)
    assert len(path) >= 3 and res.expansions >= 1
    # Radius: |s' - s - delta(s)|_i <= truncate * sigma_i(s) for every sampled hop ...
    with torch.no_grad():
        delta, std = g.transition(path[:-2])  # the states each sampled hop leaves from
    step = path[1:-1] - path[:-2] - delta
    assert torch.all(step.abs() <= cfg.truncate * std + 1e-5)
    # ... so ||s' - s|| <= ||delta|| + truncate * ||sigma||; the last hop is the goal radius.
    assert torch.all((path[1:-1] - path[:-2]).norm(dim=1)
                     <= delta.norm(dim=1) + cfg.truncate * std.norm(dim=1) + 1e-5)
    assert float((path[-1] - path[-2]).norm()) <= cfg.goal_radius + 1e-5


def test_start_within_the_goal_radius_is_one_hop(kit: Kit) -> None:
    g = kit.load_cigan()
    s = torch.zeros(g.config.s_dim)
    res = search(g, s, s + 0.1, AStarConfig())
    assert res.latents.shape == (2, g.config.s_dim) and res.expansions == 0


def test_node_budget_is_honoured(kit: Kit) -> None:
    g = kit.load_cigan()
    s = torch.zeros(g.config.s_dim)
    far = s + 1000.0
    with pytest.raises(PlanError, match=r"no plan found: the budget ran out after 3 expansions"):
        search(g, s, far, AStarConfig(max_nodes=3))


def test_time_budget_is_honoured(kit: Kit) -> None:
    import time

    g = kit.load_cigan()
    s = torch.zeros(g.config.s_dim)
    t0 = time.perf_counter()
    with pytest.raises(PlanError, match=r"budget 100000 nodes, 0\.2 s"):
        search(g, s, s + 1000.0, AStarConfig(max_nodes=100_000, max_seconds=0.2))
    assert time.perf_counter() - t0 < 1.5


def test_classifier_prunes_transitions(kit: Kit) -> None:
    g, clf = kit.load_cigan(), kit.load_classifier()
    s = torch.zeros(g.config.s_dim)
    with pytest.raises(PlanError, match=r"every sampled transition was pruned.*50 of 50"):
        search(g, s, s + 1000.0, AStarConfig(prune_threshold=1.0), classifier=clf)


def test_astar_planner_decodes_the_path(kit: Kit) -> None:
    g, clf = kit.load_cigan(), kit.load_classifier()
    start, goal, _, _, _ = scene_images(4)
    cfg = PlanConfig(planner="astar", samples=2, encode=EncodeConfig(restarts=2, steps=2),
                     astar=AStarConfig(goal_radius=50.0, prune_threshold=0.0))
    result = Planner(g, cfg, classifier=clf, domain=DOMAIN).plan(start, goal)
    plan = result.plan
    np.testing.assert_array_equal(plan.latents[0], result.start.latent)
    np.testing.assert_array_equal(plan.latents[-1], result.goal.latent)
    assert plan.images.shape == (len(plan.latents), 64, 64, 3)
    assert result.search["hops"] == plan.waypoints


def test_lazy_and_eager_pruning_find_the_same_path(kit: Kit) -> None:
    # The debug models' images barely depend on s, so every pair scores alike: scale G's
    # weights up (images then change with s) and score with a random classifier.
    g = kit.load_cigan()
    with torch.no_grad():
        for layer in g.generator.modules():
            if isinstance(layer, torch.nn.ConvTranspose2d):
                layer.weight.mul_(15.0)
    torch.manual_seed(0)
    clf = make_model("classifier", "debug").eval()
    start = torch.zeros(g.config.s_dim)
    goal = _goal_near(g, start, 5.0)
    # a threshold that prunes some transitions: the median score of sampled ones
    succ = sample_successors(g, start, 64, 3.0, torch.Generator().manual_seed(0))
    with torch.no_grad():
        o, o2 = g.generate(start[None].expand(64, -1), succ, torch.zeros(64, g.config.z_dim))
        threshold = float(clf.prob(o, o2).median())
    runs = {}
    for mode in ("lazy", "eager"):
        cfg = AStarConfig(goal_radius=0.5, prune_threshold=threshold, prune=mode,
                          max_nodes=300, max_seconds=30.0)
        runs[mode] = search(g, start, goal, cfg, classifier=clf,
                            generator=torch.Generator().manual_seed(3))
    lazy, eager = runs["lazy"], runs["eager"]
    np.testing.assert_array_equal(lazy.latents, eager.latents)
    assert lazy.expansions == eager.expansions
    assert eager.checked == 50 * eager.expansions  # every successor of every expansion
    assert lazy.checked < eager.checked  # one per popped node (+ goal-reaching successors)
    assert eager.pruned > 0  # the threshold did prune something on the way
