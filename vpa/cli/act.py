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

from vpa.cli.plan import add_model_arguments, parse_sets

NAME = "act"
HELP = "run the VPA loop or the inverse-only baseline on tasks; log each run as an episode"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``vpa act``."""
    p.add_argument("--domain", required=True, help="simulated domain, e.g. block-wall")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--task", type=Path, help="task file (JSON)")
    src.add_argument("--seed", help="random task(s): S, or A:B for seeds A..B-1")
    src.add_argument("--plan", type=Path, help="a plan file (vpa plan --out) to execute")
    add_model_arguments(p)
    p.add_argument("--method", default="vpa", help="vpa | inverse-only")
    p.add_argument("--goal-inverse", metavar="RUN",
                   help="a second inverse-model run that acts toward the real goal image "
                        "(inverse-only, --final-approach); --inverse then tracks the plan's "
                        "waypoints (e.g. one trained with `vpa train inverse --cigan`)")
    p.add_argument("--out", required=True, type=Path, help="folder of the execution episodes")
    p.add_argument("--env-param", action="append", default=[], metavar="KEY=VALUE",
                   help="make_env parameter for --seed tasks, e.g. --env-param wall=random")
    p.add_argument("--planner", default="interpolate",
                   help="interpolate | astar | graph (A* over the CIGAN's encoded training "
                        "frames; ours) | graph-frames (the same path shown as the recorded "
                        "frames)")
    p.add_argument("--waypoints", type=int, default=16, help="interpolation: transitions")
    p.add_argument("--steps-per-waypoint", type=int, default=1)
    p.add_argument("--replan", action="store_true", help="replan from every new observation")
    p.add_argument("--final-approach", action="store_true",
                   help="after the plan, spend the steps left on the real goal image "
                        "(not in the paper)")
    p.add_argument("--reconstruct-observation", choices=("auto", "on", "off"), default="auto",
                   help="track an imagined plan from G's image of the observation (auto: when "
                        "the inverse model was trained with --cigan-images both)")
    p.add_argument("--max-steps", type=int, default=100, help="step budget")
    p.add_argument("--samples", type=int, default=8, help="candidate plans per planning call")
    p.add_argument("--select", default="auto", help="auto | first | index:K")
    p.add_argument("--plan-seed", type=int, default=0, help="planning seed")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="other plan settings, e.g. --set astar.max_nodes=200")
    p.add_argument("--json", action="store_true", help="print the results as JSON")


def _seeds(text: str) -> list[int]:
    from vpa.errors import SpecError

    lo, sep, hi = text.partition(":")
    try:
        return list(range(int(lo), int(hi))) if sep else [int(text)]
    except ValueError as exc:
        raise SpecError(f"--seed {text!r}: expected S or A:B (integers)") from exc


def _tasks(args: argparse.Namespace) -> tuple[list[Any], Any]:
    """The tasks to run, and the plan to execute first (for --plan)."""
    from vpa.act.task import Task, TaskList, sample_task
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
        return tasks, None
    params = parse_sets(args.env_param)
    return [sample_task(args.domain, s, params) for s in _seeds(args.seed)], None


def run(args: argparse.Namespace) -> int:
    """Run ``vpa act``."""
    import torch

    from vpa.act.loop import ActConfig, run_task
    from vpa.act.runs import Models, parse_model_arg, tracker_defaults
    from vpa.errors import ModelError

    if args.threads:
        torch.set_num_threads(args.threads)
    cigan, inverse, classifier = parse_model_arg(args.model, args.cigan, args.inverse,
                                                 args.classifier)
    if not inverse:
        raise ModelError("vpa act needs an inverse-model run: --model CIGAN,INVERSE[,CLASSIFIER]"
                         " or --inverse RUN")
    tasks, plan_file = _tasks(args)
    models = Models.load(cigan, inverse, classifier, device=args.device,
                         goal_inverse=args.goal_inverse)
    explicit = ({} if args.reconstruct_observation == "auto"
                else {"reconstruct_observation": args.reconstruct_observation == "on"})
    cfg = ActConfig(method=args.method, planner=args.planner,
                    steps_per_waypoint=args.steps_per_waypoint, replan=args.replan,
                    final_approach=args.final_approach, max_steps=args.max_steps,
                    n_plan_samples=args.samples, select=args.select,
                    seed=args.plan_seed, waypoints=args.waypoints,
                    plan_options=parse_sets(args.set),
                    **{**tracker_defaults(models, explicit, say=args.method == "vpa"),
                       **explicit})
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
        print(json.dumps({"results": [r.to_dict() for r in results], "success_rate":
                          n_ok / len(results), "mean_final_distance": mean_d}, indent=2))
    elif len(results) > 1:
        print(f"{args.method}: {n_ok}/{len(results)} successes, mean final distance "
              f"{mean_d:.3f}")
    if not args.json:
        print(f"look at it: vpa replay {args.out} --spawn")
    return 0
