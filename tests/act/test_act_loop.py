"""The VPA loop and the inverse-only baseline: termination and complete execution episodes."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from support.plan_kit import Kit

from vpa.act import ActConfig, ExecutionLog, Models, run_task, sample_task
from vpa.act.config import paper_config
from vpa.act.control import CHOICE_NAME, InverseController
from vpa.constants import (
    TOPIC_ACTION,
    TOPIC_CONTEXT,
    TOPIC_EVENT,
    TOPIC_GOAL_IMAGE,
    TOPIC_IMAGE,
    TOPIC_PLAN_IMAGE,
    TOPIC_PLAN_LATENT,
    TOPIC_PLAN_SCORE,
    TOPIC_STATE,
    TOPIC_TRACKER_IMAGE,
)
from vpa.errors import LogWriteError, ModelError, PlanError, SpecError
from vpa.images import to_tensor
from vpa.log import EpisodeReader
from vpa.models.registry import make_model
from vpa.sim import make_env
from vpa.train.batches import CHOICE_COLUMN

FAST = {"encode": {"restarts": 2, "steps": 2}}


def act_cfg(**kw: Any) -> ActConfig:
    """The paper's loop (an interpolated plan, no final approach, the real observation) with
    ``kw``; plan fields (``waypoints``, ``samples``, ``select``, ``planner``) go to ``plan``."""
    plan: dict[str, Any] = {"planner": "interpolate", **FAST}
    for key in ("waypoints", "samples", "select", "planner"):
        if key in kw:
            plan[key] = kw.pop(key)
    return ActConfig.from_dict({"final_approach": False, "reconstruct_observation": "off",
                                **kw, "plan": plan})


@pytest.fixture(scope="module")
def models(kit: Kit) -> Models:
    return Models.load(str(kit.cigan), str(kit.inverse), str(kit.classifier))


def check_episode(path: Path, *, max_steps: int, plans: bool) -> EpisodeReader:
    """Every topic of the convention, and a 'done' event that agrees with the final state."""
    ep = EpisodeReader(path)
    assert ep.status == "complete" and ep.facts.stream == "execution"
    assert ep.facts.source == "act" and ep.facts.domain == "block-wall"
    assert set(ep.facts.extra) >= {"task", "method", "act_config", "models"}
    assert ep.facts.extra["models"]["inverse"]["index_hash"]
    want = {TOPIC_IMAGE, TOPIC_STATE, TOPIC_EVENT, TOPIC_GOAL_IMAGE, TOPIC_CONTEXT}
    if ep.steps > 1:
        want.add(TOPIC_ACTION)
    if plans:
        want |= {TOPIC_PLAN_IMAGE, TOPIC_PLAN_LATENT, TOPIC_PLAN_SCORE}
    assert set(ep.topics) == want
    events = ep.events()
    done = [e for e in events if e.kind == "done"]
    assert len(done) == 1 and events[-1].kind == "done"
    d = done[0].detail
    _, actions = ep.actions()
    s_steps, states = ep.states()
    assert d["steps"] == len(actions) == ep.steps - 1 <= max_steps
    assert list(s_steps) == list(range(ep.steps))
    dist = {e.step: e.detail["distance"] for e in events if e.kind == "distance"}
    assert sorted(dist) == list(range(ep.steps))  # one distance per step
    with make_env("block-wall") as env:
        goal = ep.facts.extra["task"]["goal_state"]
        final = env.distance(states[-1], goal)
        assert d["final_distance"] == pytest.approx(final) == pytest.approx(dist[ep.steps - 1])
        assert d["success"] == (final < env.success_threshold_m)
    assert d["reason"] in ("success", "goal", "budget", "no_plan")
    if d["reason"] == "success":
        assert d["success"]
    return ep


def test_vpa_advance_on_the_plan(models: Models, tmp_path: Path) -> None:
    task = sample_task("block-wall", 11)
    cfg = act_cfg(waypoints=4, steps_per_waypoint=2, max_steps=50, samples=3)
    r = run_task(task, models, cfg, tmp_path)
    ep = check_episode(r.path, max_steps=50, plans=True)
    assert r.plans == 1 and r.reason in ("success", "goal")
    assert r.steps <= 4 * 2 and (r.reason == "success" or r.steps == 8)
    replans = [e for e in ep.events() if e.kind == "replan"]
    assert len(replans) == 1 and replans[0].step == 0
    assert replans[0].detail["steps_per_waypoint"] == 2
    plan_id = replans[0].detail["plan"]
    lat = ep.plan_latents()
    assert [i for _, p, i, _ in lat] == list(range(5)) and {p for _, p, _, _ in lat} == {plan_id}
    assert ep.topics[TOPIC_PLAN_IMAGE] == 5
    assert {p for _, p, _, _ in ep.plan_scores()} == {0, 1, 2}  # every candidate scored
    with pytest.raises(LogWriteError, match="exists"):  # the same run again: never overwritten
        run_task(task, models, cfg, tmp_path)
    from vpa.replay import ReplayConfig, replay  # the run replays beside its plan

    (summary,) = replay(ReplayConfig(paths=(r.path,), save=tmp_path / "r.rrd")).episodes
    assert tuple(summary.plans) == (plan_id,) and summary.replans == 1
    assert summary.distances == ep.steps and not summary.warnings


def test_vpa_replan_terminates(models: Models, tmp_path: Path) -> None:
    task = sample_task("block-wall", 12)
    cfg = act_cfg(waypoints=3, replan=True, max_steps=50, samples=2)
    r = run_task(task, models, cfg, tmp_path)
    ep = check_episode(r.path, max_steps=50, plans=True)
    ids = [e.detail["plan"] for e in ep.events() if e.kind == "replan"]
    assert r.plans == len(ids) and (r.reason == "success" or len(ids) == 3)
    assert ids == sorted(ids) and len(set(ids)) == len(ids)  # unique, increasing
    # the horizon shrinks: 3, 2, 1 transitions (4, 3, 2 waypoint images)
    assert ep.topics[TOPIC_PLAN_IMAGE] == sum(range(2, 5)[::-1][: len(ids)])


def test_final_approach_spends_the_steps_left_on_the_goal_image(models: Models,
                                                                tmp_path: Path) -> None:
    task = sample_task("block-wall", 11)
    cfg = act_cfg(waypoints=3, steps_per_waypoint=2, max_steps=10, samples=2,
                    stop_at_success=False, final_approach=True)
    r = run_task(task, models, cfg, tmp_path)
    ep = check_episode(r.path, max_steps=10, plans=True)
    # 3 waypoints x 2 steps, then the 4 steps left toward the real goal: the budget ends it
    assert r.steps == 10 and r.reason == "budget"
    (event,) = [e for e in ep.events() if e.kind == "final_approach"]
    assert event.step == 6 and event.detail["steps_left"] == 4
    assert ep.facts.extra["act_config"]["final_approach"] is True
    plain = run_task(task, models, cfg.replace(final_approach=False),
                     tmp_path / "plain")
    assert plain.steps == 6 and plain.reason == "goal"  # the paper's loop stops at the plan's end


def _perturbed(model: torch.nn.Module, seed: int) -> torch.nn.Module:
    """A copy of ``model`` with other weights (a second, different inverse model)."""
    other = copy.deepcopy(model)
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in other.parameters():
            p.add_(torch.randn(p.shape, generator=gen) * 0.5)
    return other.eval()


def _actions(path: Path) -> np.ndarray:
    return EpisodeReader(path).actions()[1]


def test_goal_inverse_acts_toward_the_goal_and_inverse_tracks_the_plan(
        models: Models, kit: Kit, tmp_path: Path) -> None:
    task = sample_task("block-wall", 11)
    goal = _perturbed(models.inverse, 5)
    both = Models(cigan=models.cigan, inverse=models.inverse, classifier=models.classifier,
                  goal_inverse=goal)
    only_goal = Models(cigan=None, inverse=goal)
    assert both.goal_tracker is goal and models.goal_tracker is models.inverse
    # inverse-only acts with the goal tracker alone
    inv_only = act_cfg(method="inverse-only", max_steps=5, stop_at_success=False)
    a = _actions(run_task(task, both, inv_only, tmp_path / "a").path)
    b = _actions(run_task(task, only_goal, inv_only, tmp_path / "b").path)
    plain = _actions(run_task(task, models, inv_only, tmp_path / "plain").path)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, plain)
    # VPA: the plan's 6 steps with `inverse`, the final approach's 4 with the goal tracker
    cfg = act_cfg(waypoints=3, steps_per_waypoint=2, max_steps=10, samples=2,
                    stop_at_success=False, final_approach=True)
    two = _actions(run_task(task, both, cfg, tmp_path / "two").path)
    one = _actions(run_task(task, models, cfg, tmp_path / "one").path)
    assert two.shape == one.shape == (10, 2)
    np.testing.assert_array_equal(two[:6], one[:6])
    assert not np.array_equal(two[6:], one[6:])
    # loaded from a run directory, the role is in the provenance the episode keeps
    loaded = Models.load(str(kit.cigan), str(kit.inverse), goal_inverse=str(kit.inverse))
    r = run_task(task, loaded, inv_only, tmp_path / "loaded")
    assert EpisodeReader(r.path).facts.extra["models"]["goal_inverse"]["index_hash"]
    np.testing.assert_array_equal(_actions(r.path), plain)
    with pytest.raises(ModelError, match="goal_inverse run must hold a InverseModel"):
        Models.load(None, str(kit.inverse), goal_inverse=str(kit.cigan))


def test_inverse_only_stops_at_the_budget_or_success(models: Models, tmp_path: Path) -> None:
    r = run_task(sample_task("block-wall", 13), models,
                 act_cfg(method="inverse-only", max_steps=7), tmp_path)
    check_episode(r.path, max_steps=7, plans=False)
    assert r.plans == 0 and (r.steps == 7 or r.success)


def test_runs_on_past_success_when_asked(models: Models, tmp_path: Path) -> None:
    cfg = act_cfg(method="inverse-only", max_steps=6, stop_at_success=False)
    r = run_task(sample_task("block-wall", 15), models, cfg, tmp_path)
    check_episode(r.path, max_steps=6, plans=False)
    assert r.steps == 6 and r.reason == "budget"


def test_no_plan_is_logged(models: Models, tmp_path: Path) -> None:
    # a planning error of any kind (here: no candidate 9 among 2) ends the run as no_plan
    cfg = act_cfg(max_steps=5, samples=2, select="index:9")
    r = run_task(sample_task("block-wall", 14), models, cfg, tmp_path)
    ep = check_episode(r.path, max_steps=5, plans=False)
    assert r.reason == "no_plan" and r.steps == 0 and r.plans == 0
    err = [e.detail["error"] for e in ep.events() if e.kind == "no_plan"]
    assert len(err) == 1 and "only 2 candidate plan(s)" in err[0]


def test_act_config_is_checked() -> None:
    with pytest.raises(SpecError, match=r"unknown key\(s\) 'steps'; valid keys here: method,"):
        ActConfig.from_dict({"steps": 3})
    with pytest.raises(SpecError, match=r"^plan.astar: unknown key\(s\) 'depth'; valid keys"):
        ActConfig.from_dict({"plan": {"astar": {"depth": 3}}})
    with pytest.raises(SpecError, match="method 'rl' is not one of vpa, inverse-only"):
        ActConfig(method="rl")
    with pytest.raises(SpecError, match=r"max_steps must be >= 1, got -2"):
        ActConfig().override(["max_steps=-2"])
    with pytest.raises(SpecError, match=r"alpha must be a finite number, got nan"):
        ActConfig().override(["plan.alpha=nan"])
    cfg = ActConfig().override(["plan.select=\"index:3\"", "plan.samples=5",
                                "reconstruct_observation=false"])
    assert ActConfig.from_dict(cfg.to_dict()) == cfg and cfg.plan.samples == 5
    assert cfg.reconstruct_observation == "off"
    # the defaults are the best configuration measured; the paper's is one preset away
    best = ActConfig()
    assert (best.plan.planner, best.final_approach, best.reconstruct_observation) == (
        "graph", True, "auto")
    paper = paper_config("rope-static")
    assert (paper.plan.planner, paper.final_approach) == ("astar", False)
    # unset budgets and the redraw check come from the domain's profile
    rope = ActConfig().for_domain("rope-moving")
    assert (rope.max_steps, rope.steps_per_waypoint, rope.plan.graph.redraw_retries) == (
        40, 2, 20)
    wall = ActConfig(max_steps=7).for_domain("block-wall")
    assert (wall.max_steps, wall.steps_per_waypoint, wall.plan.graph.redraw_retries) == (7, 3, 0)
    assert "planner graph" in rope.describe() and "redraw_retries 20" in rope.describe()


def test_vpa_needs_a_cigan(kit: Kit, tmp_path: Path) -> None:
    inverse_only = Models.load(None, str(kit.inverse))
    with pytest.raises(ModelError, match="needs a CIGAN run"):
        run_task(sample_task("block-wall", 1), inverse_only, ActConfig(), tmp_path)
    with pytest.raises(ModelError, match="must hold a InverseModel"):
        Models.load(None, str(kit.cigan))


def test_two_block_actions_follow_the_env_order() -> None:
    assert f"action_{CHOICE_NAME}" == CHOICE_COLUMN
    inv = make_model("inverse", "debug", channels=3, head_dims=(2,), n_choices=2,
                     action_low=(-0.15, -0.15), action_high=(0.15, 0.15)).eval()
    with make_env("two-block") as env:
        env.reset(seed=0)
        ctl = InverseController(inv, env.action_names)
        obs = env.observe()
        a = ctl.act(obs, obs)
        assert env.action_names == ("block", "dx_m", "dy_m") and a.shape == (3,)
        assert a[0] in (0.0, 1.0) and np.all(np.abs(a[1:]) <= 0.15)
        out = inv(to_tensor(obs), to_tensor(obs))
        np.testing.assert_allclose(a[1:], out.action[0].detach().numpy(), rtol=1e-5)
        env.step(a)  # the env accepts it
    wall_inv = make_model("inverse", "debug", channels=3, head_dims=(2,),
                          action_low=(-0.05, -0.05), action_high=(0.05, 0.05))
    with pytest.raises(ModelError, match="the environment's action is"):
        InverseController(wall_inv, ("block", "dx_m", "dy_m"))
    # and a two-block model (a block choice) for block-wall, whose action has none
    with pytest.raises(ModelError, match="and 2 choices, the environment's action is"):
        InverseController(inv, ("dx_m", "dy_m"))


def test_models_of_another_domain_are_refused_before_anything_is_written(
        models: Models, tmp_path: Path) -> None:
    other = Models(cigan=models.cigan, inverse=models.inverse,
                   provenance={**models.provenance,
                               "goal_inverse": {**models.provenance["inverse"],
                                                "domain": "two-block"}})
    with pytest.raises(ModelError, match=r"the block-wall tasks need models of block-wall; "
                                         r"these were trained on \{'goal_inverse': 'two-block'"):
        run_task(sample_task("block-wall", 3), other, act_cfg(method="inverse-only"),
                 tmp_path)
    assert not any(tmp_path.iterdir())


def test_execution_log_refuses_to_end_without_done(tmp_path: Path) -> None:
    with pytest.raises(LogWriteError, match="without done"), ExecutionLog(
            tmp_path, "x", domain="block-wall", env_params={}, action_names=("dx_m", "dy_m"),
            state_names=("x", "y"), image_shape=(64, 64, 3), method="test") as log:
        log.observe(0, np.zeros((64, 64, 3), np.uint8), np.zeros(2), distance=1.0)
    assert not (tmp_path / "x.mcap").exists() and (tmp_path / "x.mcap.partial").exists()


def test_graph_planner_builds_its_graph_once_from_the_cigans_dataset(
        models: Models, kit: Kit, tmp_path: Path) -> None:
    cfg = act_cfg(planner="graph", waypoints=4, steps_per_waypoint=1, max_steps=20,
                    samples=2)
    r = run_task(sample_task("block-wall", 11), models, cfg, tmp_path / "a")
    ep = check_episode(r.path, max_steps=20, plans=True)
    assert r.plans == 1 and 2 <= ep.topics[TOPIC_PLAN_IMAGE] <= 5
    graph = models.latent_graph(cfg.plan.graph)
    assert graph.num_nodes == len(np.load(kit.dataset / "index" / "frames.npy", mmap_mode="r"))
    run_task(sample_task("block-wall", 12), models, cfg, tmp_path / "b")
    assert models.latent_graph(cfg.plan.graph) is graph  # built once per config
    bare = Models(cigan=models.cigan, inverse=models.inverse)  # no provenance: no dataset
    with pytest.raises(PlanError, match="records no dataset"):
        run_task(sample_task("block-wall", 13), bare, cfg, tmp_path / "c")


def test_reconstructed_observation_is_what_the_tracker_sees(models: Models,
                                                            tmp_path: Path) -> None:
    from vpa.act.task import make_task_env
    from vpa.plan.decode import reconstruct
    from vpa.plan.planner import Planner

    task = sample_task("block-wall", 11)
    cfg = act_cfg(waypoints=3, steps_per_waypoint=1, max_steps=3, samples=2,
                    stop_at_success=False, reconstruct_observation="on")
    r = run_task(task, models, cfg, tmp_path / "rec")
    ep = EpisodeReader(r.path)
    _, obs = ep.frames()
    _, plan = ep.frames(TOPIC_PLAN_IMAGE)
    env = make_task_env(task)
    try:
        env.set_state(task.goal_state)
        goal_image = env.observe()
        env.set_state(task.start_state)
        ctx = env.context()
    finally:
        env.close()
    # the same plan again, for its z
    result = Planner(models.cigan, cfg.plan, classifier=models.classifier,
                     domain="block-wall").plan(obs[0], goal_image, context=ctx, seed=cfg.seed)
    np.testing.assert_array_equal(result.plan.images, plan)
    ctl = InverseController(models.inverse, ("dx_m", "dy_m"))
    seen = reconstruct(models.cigan, obs[0], result.plan.noise, ctx)
    assert seen.shape == obs[0].shape and not np.array_equal(seen, obs[0])
    # the first action answers (G's image of o_0, waypoint 1); without the option, (o_0, ...)
    first = _actions(r.path)[0]
    np.testing.assert_allclose(first, ctl.act(seen, plan[1]), rtol=1e-6, atol=1e-7)
    # the episode keeps what the tracker was given, one image per tracking step
    steps, given = ep.frames(TOPIC_TRACKER_IMAGE)
    assert list(steps) == [0, 1, 2]
    np.testing.assert_array_equal(given[0], seen)
    plain_cfg = cfg.replace(reconstruct_observation="off")
    plain = _actions(run_task(task, models, plain_cfg, tmp_path / "plain").path)[0]
    np.testing.assert_allclose(plain, ctl.act(obs[0], plan[1]), rtol=1e-6, atol=1e-7)
    assert not np.allclose(first, plain)
