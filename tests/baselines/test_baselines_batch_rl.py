"""The batch-RL baseline: fitted Q-iteration learns to move toward the goal; its runs log."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from vpa.baselines.batch_rl import (
    BatchRLVariant,
    FQIConfig,
    Goal,
    LabelledData,
    fit_q,
    load_labelled,
    run_batch_rl,
    true_distances,
)
from vpa.errors import ModelError
from vpa.evaluate.executions import read_outcome
from vpa.evaluate.suites import load_suite

STEP = 0.1
FAST = FQIConfig(hidden=(32, 32), iterations=4, steps_per_iteration=60, batch_size=64,
                 n_action_samples=8, n_act_samples=200)


def _point_mass(n: int = 2000, seed: int = 0) -> LabelledData:
    """Random pokes of a point in [-1, 1]^2: s' = clip(s + a), |a| <= 0.1 per axis."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, (n, 2))
    a = rng.uniform(-STEP, STEP, (n, 2))
    s2 = np.clip(s + a, -1, 1)
    return LabelledData(
        domain="point", variant=BatchRLVariant(), state=s.astype(np.float32),
        next_state=s2.astype(np.float32), true_next=s2, embedded_next=None,
        action=a.astype(np.float32), choice=None, action_names=("dx", "dy"),
        action_low=np.array([-STEP, -STEP]), action_high=np.array([STEP, STEP]),
        env_action_names=("dx", "dy"), source={})


def test_fqi_learns_to_move_toward_the_goal() -> None:
    goal = np.array([0.5, -0.4])
    fq = fit_q(_point_mass(), Goal(goal), FAST)
    rng = np.random.default_rng(1)
    gen = torch.Generator().manual_seed(1)
    states = rng.uniform(-1, 1, (80, 2))
    states = states[np.linalg.norm(states - goal, axis=1) > 0.3]
    cos = []
    for s in states:
        a, choice, _ = fq.act(s, gen)
        assert choice is None and np.all(np.abs(a) <= STEP + 1e-9)
        d = goal - s
        cos.append(a @ d / (np.linalg.norm(a) * np.linalg.norm(d)))
    assert np.mean(cos) > 0.6, f"greedy actions do not point at the goal: mean cos {cos}"
    # greedy rollouts get much closer than where they started
    start = np.linalg.norm(states[:15] - goal, axis=1)
    end = []
    for s in states[:15]:
        x = s.copy()
        for _ in range(25):
            x = np.clip(x + fq.act(x, gen)[0], -1, 1)
        end.append(np.linalg.norm(x - goal))
    assert np.mean(end) < 0.5 * np.mean(start)
    assert len(fq.history) == FAST.iterations and fq.history[-1]["loss"] < fq.history[0]["loss"]


def test_q_prefers_actions_toward_the_goal() -> None:
    fq = fit_q(_point_mass(), Goal(np.array([0.0, 0.0])), FAST)
    s = np.array([[0.6, 0.0], [-0.6, 0.0]])
    toward = fq.q(s, np.array([[-STEP, 0.0], [STEP, 0.0]]))
    away = fq.q(s, np.array([[STEP, 0.0], [-STEP, 0.0]]))
    assert np.all(toward > away)


def test_true_distances_match_the_env() -> None:
    from vpa.sim import make_env

    for domain in ("two-block", "rope-static"):
        with make_env(domain) as env:
            env.reset(seed=3)
            rng = np.random.default_rng(0)
            states = np.stack([env.sample_state(rng) for _ in range(4)])
            goal = env.sample_state(rng)
            want = [env.distance(s, goal) for s in states]
        assert true_distances(domain, states, goal) == pytest.approx(want)


def test_load_labelled_and_a_logged_two_block_run(kits, tmp_path: Path) -> None:
    kit = kits("two-block", vae=True)
    pos = load_labelled(kit.dataset, BatchRLVariant("positions", "real-r", 20))
    assert len(pos) == 20 and pos.state.shape == (20, 4) and pos.choice is not None
    assert pos.action_names == ("dx_m", "dy_m") and pos.env_action_names[0] == "block"
    assert pos.source["available_transitions"] == 6 * 8
    np.testing.assert_array_equal(pos.env_action(np.array([0.1, -0.1]), 1), [1.0, 0.1, -0.1])
    with pytest.raises(ModelError, match="give a VAE run"):
        load_labelled(kit.dataset, BatchRLVariant("image", "embedded-r", 0))
    img = load_labelled(kit.dataset, BatchRLVariant("image", "embedded-r", 0), vae=kit.vae)
    assert len(img) == 48 and img.state.shape[1] == img.embedded_next.shape[1] == 4  # debug L

    task = load_suite("two-block").tasks[0]
    debug = FQIConfig.preset("debug")
    for data in (pos, img):
        result = run_batch_rl(task, data, tmp_path, config=debug, max_steps=4)
        o = read_outcome(result.path)
        assert o.method == o.label == data.variant.name
        assert (o.success, o.steps, o.final_distance) == (
            result.success, result.steps, result.final_distance)
        assert 1 <= o.steps <= 4 and o.task_id == task.task_id
        assert o.details["transitions"] == len(data)
    with pytest.raises(ModelError, match="is a block-wall task"):
        run_batch_rl(load_suite("block-wall").tasks[0], pos, tmp_path, config=debug)
