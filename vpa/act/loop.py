"""The VPA loop (paper, section IV) and the inverse-only baseline, each run logged as an episode.

VPA: plan from the current observation to the goal image; track the plan waypoint by
waypoint with the inverse model, ``steps_per_waypoint`` actions per waypoint, each from the
newest observation; then either advance on the plan (the paper's choice, ``replan=False``) or
replan from the new observation (``replan=True``; an interpolated replan keeps the remaining
horizon, so the plan shrinks by one waypoint per replan and the loop still ends). Stops at
success (unless ``stop_at_success=False``), when the plan runs out (``goal``: its last
waypoint, the goal image, was tracked), or at ``max_steps`` (``budget``); ``no_plan`` when
the first plan cannot be made (a failed replan is logged and the current plan kept). With
``final_approach=True`` (not in the paper) the steps left after the plan act toward the real
goal image, as inverse-only does, and the run ends at success or the budget.

Inverse-only (Nair et al.): u = M(o_t, o_goal) every step until success (if it stops there)
or ``max_steps``. Acting toward the real goal image (inverse-only, the final approach) uses
``models.goal_tracker``: the second inverse model when one is loaded (``--goal-inverse``).

Every run writes one ``execution`` episode into ``out_dir`` (:class:`ExecutionLog`), from which
every result can be recomputed: facts.domain and facts.env_params (the scene, ``env.params()``)
and facts.extra = ``{"task", "method", "act_config", "models"}``. Each ``replan`` event's
detail carries ``steps_per_waypoint``: the replay convention shows waypoint i at step t + i,
which is where it is tracked only with one step per waypoint (the default).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vpa.act.config import METHODS as METHODS  # re-exported
from vpa.act.config import ActConfig, ActMethod, Switch
from vpa.act.config import paper_config as paper_config  # re-exported
from vpa.act.control import InverseController
from vpa.act.execution_log import ExecutionLog
from vpa.act.runs import Models
from vpa.act.task import Task, make_task_env
from vpa.errors import ModelError, PlanError
from vpa.plan.decode import reconstruct
from vpa.plan.planner import GRAPH_PLANNERS, Planner, PlannerKind, PlanResult


@dataclass
class ExecutionResult:
    """What one execution did.

    Attributes:
        path: the execution episode.
        success: the final state is within the domain's success threshold of the goal.
        final_distance: the env's distance from the final state to the goal state.
        steps: actions taken.
        plans: plans adopted (0 for inverse-only).
        seconds: wall time of the run.
        reason: why it stopped (``success``, ``goal``, ``budget``, ``no_plan``).
    """

    path: Path
    success: bool
    final_distance: float
    steps: int
    plans: int
    seconds: float
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict."""
        d = dataclasses.asdict(self)
        d["path"] = str(self.path)
        return d


def episode_id_for(task: Task, cfg: ActConfig, models: Models) -> str:
    """``<task_id>-<method>-<8 hex>``: the hash covers the task, the config (as it runs:
    :meth:`ActConfig.for_domain`, :meth:`ActConfig.for_models`) and the models."""
    blob = json.dumps({"task": task.to_dict(), "cfg": cfg.to_dict(),
                       "models": models.provenance}, sort_keys=True, default=str)
    return f"{task.task_id}-{cfg.method}-{hashlib.sha256(blob.encode()).hexdigest()[:8]}"


class _Run:
    """The state of one execution: the env, the log, the latest observation, the counters."""

    def __init__(self, env: Any, log: ExecutionLog, goal: np.ndarray, max_steps: int,
                 stop_at_success: bool) -> None:
        self.env = env
        self.log = log
        self.goal = goal
        self.max_steps = max_steps
        self.stop_at_success = stop_at_success
        self.step = 0
        self.obs = env.observe()
        self.state = env.get_state()
        self.distance = env.distance(self.state, goal)
        self.success = bool(env.is_success(self.state, goal))
        log.observe(0, self.obs, self.state, distance=self.distance)

    @property
    def out_of_steps(self) -> bool:
        return self.step >= self.max_steps

    @property
    def stop(self) -> bool:
        """Stop now because the goal is reached (when the run stops at success)."""
        return self.success and self.stop_at_success

    def take(self, action: np.ndarray) -> None:
        obs, _, terminated, _, info = self.env.step(action)
        self.log.action(self.step, info["action"])  # what was applied (clipped to bounds)
        self.step += 1
        self.obs, self.state = obs, info["state"]
        self.distance = float(info["distance"])
        self.success = bool(terminated)
        self.log.observe(self.step, obs, self.state, distance=self.distance)


def run_task(task: Task, models: Models, cfg: ActConfig, out_dir: str | Path, *,
             plan: PlanResult | None = None, episode_id: str | None = None,
             extra: Mapping[str, Any] | None = None) -> ExecutionResult:
    """Run one task and log it as an execution episode in ``out_dir``.

    Args:
        task: the scene, start and goal.
        models: the inverse model, and the CIGAN (and classifier) for ``vpa``.
        cfg: the method and its settings.
        out_dir: folder of the execution episode (created).
        plan: a reviewed plan to execute first (``vpa act --plan``) instead of planning.
        episode_id: the episode id (default :func:`episode_id_for`).
        extra: more facts for the episode (e.g. the plan file executed).

    Returns:
        The outcome; the episode is at ``result.path``.

    Raises:
        ModelError: ``vpa`` without a CIGAN (and without a given plan), or models that do not
            fit the domain.
        SimError: the task's scene or states are invalid.
        LogWriteError: the episode exists already.
    """
    t0 = time.perf_counter()
    cfg = cfg.for_domain(task.domain).for_models(models)  # the settings that run, logged
    vpa = cfg.method is ActMethod.VPA
    if vpa and (plan is None or cfg.replan):
        models.require_cigan("method 'vpa'" if plan is None else "replanning")
    models.check_domain(task.domain)
    env = make_task_env(task)
    try:
        controller = InverseController(models.inverse, env.action_names)
        goal_controller = (controller if models.goal_tracker is models.inverse
                           else InverseController(models.goal_tracker, env.action_names))
        for c in (controller, goal_controller):
            if c.channels != env.image_shape[2]:
                raise ModelError(f"the models read {c.channels}-channel images, "
                                 f"{task.domain} renders {env.image_shape[2]}; use its models")
        goal_state = env.check_state(task.goal_state)
        env.set_state(goal_state)
        goal_image = env.observe()
        env.set_state(task.start_state)
        context = env.context() if env.has_context else None
        facts_extra = {"task": task.to_dict(), "act_config": cfg.to_dict(),
                       "models": models.provenance, **(extra or {})}
        eid = episode_id or episode_id_for(task, cfg, models)
        with ExecutionLog(out_dir, eid, domain=task.domain, env_params=env.params(),
                          action_names=env.action_names, state_names=env.state_names,
                          image_shape=env.image_shape, method=cfg.method.value, extra=facts_extra,
                          seed=cfg.seed) as log:
            log.start(goal_image=goal_image, context=context,
                      detail={"task_id": task.task_id, "reset_seed": task.reset_seed})
            run = _Run(env, log, goal_state, cfg.budget, cfg.stop_at_success)
            if run.stop:
                reason = "success"
            elif vpa:
                reason = _track_plans(run, models, cfg, controller, goal_controller,
                                      goal_image, context, task.domain, plan)
            else:
                reason = _track_goal(run, goal_controller, goal_image)
            path = log.done(run.step, success=run.success, final_distance=run.distance,
                            steps=run.step, reason=reason)
            plans = log.plans
    finally:
        env.close()
    return ExecutionResult(path=path, success=run.success, final_distance=run.distance,
                           steps=run.step, plans=plans, seconds=time.perf_counter() - t0,
                           reason=reason)


def _track_goal(run: _Run, controller: InverseController, goal_image: np.ndarray) -> str:
    """Inverse-only: act toward the goal image until success or the budget."""
    while not run.stop and not run.out_of_steps:
        run.take(controller.act(run.obs, goal_image))
    return "success" if run.stop else "budget"


def _track_plans(run: _Run, models: Models, cfg: ActConfig, controller: InverseController,
                 goal_controller: InverseController, goal_image: np.ndarray,
                 context: np.ndarray | None, domain: str, given: PlanResult | None) -> str:
    """VPA: plan, track waypoint by waypoint, advance or replan; returns the stop reason."""
    planner = None
    if models.cigan is not None:
        plan_cfg = cfg.plan
        graph = (models.latent_graph(plan_cfg.graph) if plan_cfg.planner in GRAPH_PLANNERS
                 else None)
        planner = Planner(models.cigan, plan_cfg, classifier=models.classifier,
                          domain=domain, graph=graph)
    goal_enc = None if given is None else given.goal

    def make_plan(horizon: int) -> PlanResult | None:
        nonlocal goal_enc
        if planner is None:
            raise ModelError("replanning needs a CIGAN run: pass --model CIGAN_RUN,INVERSE_RUN")
        try:
            result = planner.plan(run.obs, goal_image, context=context, goal_encoding=goal_enc,
                                  waypoints=horizon, seed=cfg.seed + 1009 * run.log.plans)
        except PlanError as exc:
            run.log.event(run.step, "no_plan", {"error": str(exc)})
            return None
        goal_enc = result.goal
        run.log.plan(run.step, result, {"steps_per_waypoint": cfg.per_waypoint,
                                        "seconds": result.timings.get("total", 0.0)})
        return result

    current = given
    if current is not None:
        run.log.plan(run.step, current, {"steps_per_waypoint": cfg.per_waypoint,
                                         "given": True})
    else:
        current = make_plan(cfg.plan.waypoints)
    if current is None:
        return "no_plan"
    targets = list(current.plan.images[1:])  # waypoint 0 is the current observation
    cigan = models.cigan

    def view(plan: PlanResult) -> Callable[[np.ndarray], np.ndarray]:
        """How the tracker sees the observation while following ``plan``."""
        if (cfg.reconstruct_observation is not Switch.ON or cigan is None
                or plan.planner == PlannerKind.GRAPH_FRAMES):
            return lambda obs: obs
        noise = plan.plan.noise
        return lambda obs: reconstruct(cigan, obs, noise, context)

    seen = view(current)
    while targets:
        target = targets.pop(0)
        for _ in range(cfg.per_waypoint):
            if run.out_of_steps:
                return "budget"
            shown = seen(run.obs)
            if shown is not run.obs:
                run.log.tracker_view(run.step, shown)
            run.take(controller.act(shown, target))
            if run.stop:
                return "success"
        if cfg.replan and targets:
            fresh = make_plan(len(targets))
            if fresh is not None:
                targets = list(fresh.plan.images[1:])
                seen = view(fresh)
    if cfg.final_approach:
        run.log.event(run.step, "final_approach", {"steps_left": cfg.budget - run.step})
        return _track_goal(run, goal_controller, goal_image)
    return "goal"
