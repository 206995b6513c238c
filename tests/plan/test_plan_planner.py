"""Interpolation plans: requested start and goal, candidates, scores, selection."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from support.plan_kit import DOMAIN, Kit, scene_images

from vpa.errors import PlanError, SpecError
from vpa.plan import EncodeConfig, PlanConfig, Planner
from vpa.plan.decode import decode_paths
from vpa.plan.interpolate import interpolate

FAST = EncodeConfig(restarts=2, steps=2)


def test_interpolation_runs_exactly_from_start_to_goal() -> None:
    a, b = torch.randn(5), torch.randn(5)
    path = interpolate(a, b, 7)
    assert path.shape == (8, 5)
    assert torch.equal(path[0], a) and torch.equal(path[-1], b)
    steps = (path[1:] - path[:-1]).norm(dim=1)
    assert torch.allclose(steps, steps[0].expand_as(steps), atol=1e-5)  # equal steps
    with pytest.raises(PlanError, match="at least 1 transition"):
        interpolate(a, b, 0)


def test_plan_has_the_encoded_start_and_goal(kit: Kit) -> None:
    g, clf = kit.load_cigan(), kit.load_classifier()
    start, goal, _, _, _ = scene_images(2)
    cfg = PlanConfig(waypoints=5, samples=3, encode=FAST)
    result = Planner(g, cfg, classifier=clf, domain=DOMAIN).plan(start, goal)
    assert len(result.candidates) == 3
    for cand in result.candidates:
        assert cand.latents.shape == (6, g.config.s_dim)
        np.testing.assert_array_equal(cand.latents[0], result.start.latent)
        np.testing.assert_array_equal(cand.latents[-1], result.goal.latent)
        assert cand.images.shape == (6, 64, 64, 3)
        assert set(cand.scores) == {"score", "classifier", "objects", "latent_length"}
        # the autoselect score: mean over transitions of (1 + c)^2 + 3 f
        expect = ((1 + cand.classifier) ** 2 + 3 * cand.objects).mean()
        assert cand.scores["score"] == pytest.approx(expect)
        assert 0.0 <= cand.scores["classifier"] <= 1.0
    np.testing.assert_array_equal(result.candidates[0].noise, result.start.noise)
    best = int(np.argmax([c.scores["score"] for c in result.candidates]))
    assert result.chosen == best
    assert set(result.timings) == {"encode", "search", "decode", "score", "total"}


def test_selection_rules_and_no_classifier(kit: Kit) -> None:
    g = kit.load_cigan()
    start, goal, _, _, _ = scene_images(3)
    first = Planner(g, PlanConfig(waypoints=3, samples=4, select="index:2", encode=FAST),
                    domain=DOMAIN).plan(start, goal)
    assert first.chosen == 2
    for cand in first.candidates:  # no classifier: c = 0, the score is 1 + 3f
        assert np.all(cand.classifier == 0)
        np.testing.assert_allclose(cand.transitions, 1 + 3 * cand.objects)
    with pytest.raises(PlanError, match="only 4 candidate"):
        Planner(g, PlanConfig(waypoints=3, samples=4, select="index:4", encode=FAST)).plan(
            start, goal)
    with pytest.raises(SpecError, match="select 'best'"):
        PlanConfig(select="best")
    with pytest.raises(SpecError, match=r"astar: unknown key\(s\) 'radius'; valid keys here: "
                                         r"relaxation,"):
        PlanConfig.from_dict({"astar": {"radius": 2}})


def test_batched_and_unbatched_decoding_agree(kit: Kit) -> None:
    g = kit.load_cigan()
    paths = torch.randn(3, 5, g.config.s_dim)
    z = torch.randn(3, g.config.z_dim)
    one = decode_paths(g, paths, z, batch_size=1)
    allb = decode_paths(g, paths, z)
    assert one.shape == (3, 5, 3, 64, 64)
    torch.testing.assert_close(one, allb, atol=1e-5, rtol=1e-4)
    # waypoint 1 is the first image of pair (s1, s2): the same pair decoded alone
    o, _ = g.generate(paths[:, 1], paths[:, 2], z)
    torch.testing.assert_close(allb[:, 1], o, atol=1e-5, rtol=1e-4)


def test_wrong_images_are_refused(kit: Kit) -> None:
    g = kit.load_cigan()
    planner = Planner(g, PlanConfig(encode=FAST))
    with pytest.raises(PlanError, match="expected a uint8 64×64 image"):
        planner.plan(np.zeros((32, 32, 3), np.uint8), np.zeros((64, 64, 3), np.uint8))
    with pytest.raises(PlanError, match="has 1 channel"):
        planner.plan(np.zeros((64, 64, 1), np.uint8), np.zeros((64, 64, 3), np.uint8))

