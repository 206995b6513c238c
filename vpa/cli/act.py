"""``vpa act --domain D --task T.json|--seed S|--plan plan.mcap --model ... --out DIR``.

Runs the VPA loop (or the inverse-only baseline) on simulated tasks and writes one execution
episode per task into ``--out``: tasks from a file (one task, a list, or ``{"tasks": [...]}``),
random start/goal pairs (``--seed S``, or ``--seed A:B`` for seeds A..B-1), or the start and
goal of a reviewed plan file (``--plan``), whose plan is executed first.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from vpa.act.config import ActConfig
from vpa.cli._options import add_flags, add_set, flag_values
from vpa.cli.plan import add_model_arguments, parse_params
from vpa.config import Compute
from vpa.plan.config import PlanConfig

NAME = "act"
HELP = "run the VPA loop or the inverse-only baseline on tasks; log each run as an episode"


ACT_FLAGS = ("method", "steps_per_waypoint", "replan", "max_steps", "final_approach",
             "reconstruct_observation")
PLAN_FLAGS = ("planner", "waypoints", "samples", "select", "seed")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``vpa act``."""
    p.add_argument("--domain", required=True, help="simulated domain, e.g. block-wall")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--task", type=Path, help="task file (JSON)")
    src.add_argument("--seed", help="random task(s): S, or A:B for seeds A..B-1")
    src.add_argument("--plan", type=Path, help="a plan file (vpa plan --out) to execute")
    add_model_arguments(p)
    p.add_argument("--goal-inverse", metavar="RUN",
                   help="a second inverse-model run that acts toward the real goal image "
                        "(inverse-only, the final approach); --inverse then tracks the plan's "
                        "waypoints (e.g. one trained with `vpa train inverse --cigan`)")
    p.add_argument("--out", required=True, type=Path, help="folder of the execution episodes")
    p.add_argument("--env-param", action="append", default=[], metavar="KEY=VALUE",
                   help="make_env parameter for --seed tasks (a TOML literal value), e.g. "
                        "--env-param wall=random")
    p.add_argument("--preset", choices=sorted(ActConfig.PRESET_TABLE), default="best",
                   help="best: the best configuration measured (graph plan, tracking from G's "
                        "images where the tracker was trained on them, final approach, the "
                        "domain's graph settings); paper: the paper's VPA (its planner for the "
                        "domain, no final approach) (default: best)")
    add_flags(p, ActConfig, ACT_FLAGS, defaults={"steps_per_waypoint": "the domain's",
                                                 "max_steps": "the domain's",
                                                 "final_approach": "the preset's",
                                                 "reconstruct_observation": "the preset's"})
    add_flags(p, PlanConfig, PLAN_FLAGS, flags={"seed": "--plan-seed"},
              defaults={"planner": "the preset's: graph, or the paper's for the domain"})
    add_set(p, "plan.graph.redraw_retries=20 --set plan.astar.max_nodes=200",
            "ActConfig field (the planner's under plan.)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")


def act_config(args: argparse.Namespace, domain: str) -> ActConfig:
    """The execution settings: the preset, the flags given, then ``--set``."""
    from vpa.act.config import paper_config

    cfg = paper_config(domain) if args.preset == "paper" else ActConfig.preset(args.preset)
    plan = flag_values(args, PlanConfig, PLAN_FLAGS)
    if plan:
        cfg = cfg.replace(plan=cfg.plan.replace(**plan))
    acts = flag_values(args, ActConfig, ACT_FLAGS)
    return (cfg.replace(**acts) if acts else cfg).override(args.set)


def _tasks(args: argparse.Namespace) -> tuple[list[Any], Any]:
    """The tasks to run, and the plan to execute first (for --plan)."""
    from vpa.act.task import Task, TaskList, parse_seeds, require_unsolved, sample_task
    from vpa.errors import PlanError, SpecError

    if args.plan is not None:
        from vpa.plan.plan_log import read_plan_file

        pf = read_plan_file(args.plan)
        if pf.facts.domain and pf.facts.domain != args.domain:
            raise PlanError(f"{args.plan}: a {pf.facts.domain} plan, not {args.domain}")
        s, g = pf.start.get("state"), pf.goal.get("state")
        if s is None or g is None:
            raise PlanError(f"{args.plan}: the plan's start or goal has no ground-truth state "
                            "(it came from an image file); make the plan from EPISODE:STEP "
                            "frames so the simulated object can be placed")
        task = Task(task_id=f"plan-{pf.facts.episode_id}", domain=args.domain,
                    env_params=dict(pf.facts.env_params), start_state=tuple(s),
                    goal_state=tuple(g), reset_seed=max(int(pf.start.get("reset_seed", 0)), 0))
        require_unsolved(task)
        return [task], pf
    if args.task is not None:
        try:
            data = json.loads(args.task.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise SpecError(f"{args.task}: not a readable JSON task file: {exc}") from exc
        tasks = list(TaskList.from_json(data, str(args.task)).tasks)
        wrong = [t.task_id for t in tasks if t.domain != args.domain]
        if wrong:
            raise SpecError(f"{args.task}: tasks {wrong} are not {args.domain} tasks")
        for task in tasks:
            try:
                require_unsolved(task)
            except SpecError as exc:
                raise SpecError(f"{args.task}: {exc}") from exc
        return tasks, None
    params = parse_params(args.env_param, "--env-param")
    return [sample_task(args.domain, s, params) for s in parse_seeds(args.seed)], None


def run(args: argparse.Namespace) -> int:
    """Run ``vpa act``."""
    import sys

    import torch

    from vpa.act.loop import run_task
    from vpa.act.runs import Models, parse_model_arg
    from vpa.errors import ModelError

    cfg = act_config(args, args.domain)  # a bad setting fails before anything loads
    compute = Compute.from_dict(flag_values(args, Compute))
    if compute.threads:
        torch.set_num_threads(compute.threads)
    cigan, inverse, classifier = parse_model_arg(args.model, args.cigan, args.inverse,
                                                 args.classifier)
    if not inverse:
        raise ModelError("vpa act needs an inverse-model run: --model CIGAN,INVERSE[,CLASSIFIER]"
                         " or --inverse RUN")
    tasks, plan_file = _tasks(args)
    models = Models.load(cigan, inverse, classifier, device=compute.torch_device,
                         goal_inverse=args.goal_inverse)
    if cfg.method == "vpa" and (problem := models.tracker_mismatch()):
        print(f"warning: {problem}", file=sys.stderr)
    cfg = cfg.for_domain(args.domain).for_models(models)
    print(f"configuration: {cfg.describe()} (preset {args.preset}; change it with --set KEY="
          "VALUE, --preset paper for the paper's)", file=sys.stderr)
    results = []
    for task in tasks:
        extra = {"plan_file": str(plan_file.path)} if plan_file is not None else None
        r = run_task(task, models, cfg, args.out,
                     plan=plan_file.result if plan_file is not None else None, extra=extra)
        results.append(r)
        if not args.json:
            print(f"{task.task_id}: {'success' if r.success else 'failure'} ({r.reason}), "
                  f"final distance {r.final_distance:.3f}, {r.steps} steps, {r.plans} plan(s), "
                  f"{r.seconds:.1f} s → {r.path}")
    n_ok = sum(r.success for r in results)
    mean_d = sum(r.final_distance for r in results) / len(results)
    if args.json:
        print(json.dumps({"configuration": cfg.to_dict(),
                          "results": [r.to_dict() for r in results], "success_rate":
                          n_ok / len(results), "mean_final_distance": mean_d}, indent=2))
    elif len(results) > 1:
        print(f"{cfg.method}: {n_ok}/{len(results)} successes, mean final distance "
              f"{mean_d:.3f}")
    if not args.json:
        print(f"look at it: vpa replay {args.out} --spawn")
    return 0
