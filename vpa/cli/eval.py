"""``vpa eval SUITE --methods M,... --out runs/NAME`` and ``vpa eval --make-suite KIND``.

    vpa eval block-wall --methods vpa,vpa:hand,inverse-only --cigan runs/bw-cigan \\
        --inverse runs/bw-inverse --classifier runs/bw-clf --out runs/eval-bw
    vpa eval two-block --methods vpa,batch-rl --cigan ... --inverse ... \\
        --vae runs/tb-vae --dataset datasets/two-block --out runs/eval-tb
    vpa eval --make-suite rope-moving --seed 9004 --write suites/rope-moving.json
    vpa eval --check-suite rope-moving --dataset datasets/rope-moving
"""

from __future__ import annotations

import argparse
import json
import sys

from vpa.cli._options import add_flags, add_set, flag_values
from vpa.evaluate.config import EvalConfig
from vpa.evaluate.methods import split_methods
from vpa.parallel import add_ray_argument

NAME = "eval"
HELP = ("run a task suite with each method (vpa, vpa:hand, inverse-only, batch-rl:...), log "
        "every execution, report the paper's tables; resumable")


FLAGS = ("tasks", "hand_candidates", "seed", "device", "threads", "rl_preset")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``vpa eval``."""
    p.add_argument("suite", nargs="?",
                   help="suite file or kind: two-block | block-wall | rope-static | rope-moving")
    p.add_argument("--methods", action="append", default=[],
                   help="comma-separated (default: best,inverse-only): best (the best "
                        "configuration measured: vpa+graph+final, a graph plan, tracked from "
                        "G's images where the tracker was trained on them, then the final "
                        "approach), vpa, vpa:hand, vpa:first (the paper's VPA: its planner for "
                        "the domain; each also as vpa+final..., and with a planner first: "
                        "vpa+graph, vpa+astar:hand), inverse-only, batch-rl:STATE,REWARD,COUNT "
                        "(e.g. batch-rl:positions,real-r,2k), batch-rl (the six of Table I)")
    p.add_argument("--out", help="run folder (an existing run is resumed)")
    p.add_argument("--model", help="CIGAN[,INVERSE[,CLASSIFIER]] runs, as `vpa act --model`")
    p.add_argument("--cigan", help="CIGAN run (vpa)")
    p.add_argument("--inverse", help="inverse-model run (vpa, inverse-only)")
    p.add_argument("--classifier", help="classifier run (plan autoselection, A* pruning)")
    p.add_argument("--goal-inverse", metavar="RUN",
                   help="a second inverse-model run that acts toward the real goal image "
                        "(inverse-only and the final approach); --inverse then tracks the "
                        "plans' waypoints")
    p.add_argument("--vae", help="VAE run (batch-rl image variants)")
    p.add_argument("--dataset", help="labelled dataset (batch-rl); with --check-suite: the "
                                     "recording the tasks must be unseen by")
    add_flags(p, EvalConfig, FLAGS, defaults={"seed": "0; with --make-suite: the suite's"})
    add_set(p, "act.max_steps=80 --set act.plan.graph.redraw_retries=20 --set "
               "rl.iterations=20", "EvalConfig field (the execution's under act., batch RL's "
               "under rl.)")
    p.add_argument("--no-figure", action="store_true", help="skip report.png")
    p.add_argument("--make-suite", metavar="KIND", help="generate a suite file and exit")
    p.add_argument("--write", metavar="PATH",
                   help="with --make-suite: the file (default suites/KIND.json)")
    p.add_argument("--check-suite", metavar="SUITE",
                   help="check a suite's constraints (and with --dataset, that it is unseen)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_ray_argument(p)


def _make_suite(args: argparse.Namespace) -> int:
    from vpa.evaluate.suites import SUITES_DIR, check_suite, make_suite

    given = flag_values(args, EvalConfig, ("seed", "tasks"))
    suite = make_suite(args.make_suite, seed=given.get("seed"), tasks=given.get("tasks") or None)
    problems = check_suite(suite)
    path = suite.save(args.write or SUITES_DIR / f"{args.make_suite}.json")
    summary = {"path": str(path), "name": suite.name, "tasks": len(suite.tasks),
               "seed": suite.seed, "constraints": suite.constraints, "problems": problems}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {path}: {len(suite.tasks)} {suite.domain} tasks (seed {suite.seed}), "
              f"constraints {suite.constraints}")
        for pr in problems:
            print(f"  problem: {pr}")
    return 1 if problems else 0


def _check_suite(args: argparse.Namespace) -> int:
    from vpa.evaluate.suites import check_suite, check_unseen, load_suite

    suite = load_suite(args.check_suite)
    problems = check_suite(suite)
    if args.dataset:
        problems += check_unseen(suite, args.dataset)
    if args.json:
        print(json.dumps({"suite": suite.name, "tasks": len(suite.tasks),
                          "problems": problems}, indent=2))
    else:
        print(f"{suite.name}: {len(suite.tasks)} tasks, "
              f"{'every constraint holds' if not problems else f'{len(problems)} problem(s)'}")
        for pr in problems:
            print(f"  {pr}")
    return 1 if problems else 0


def run(args: argparse.Namespace) -> int:
    """Run ``vpa eval``."""
    from vpa.errors import SpecError

    if args.make_suite:
        return _make_suite(args)
    if args.check_suite:
        return _check_suite(args)
    if not args.suite or not args.out:
        raise SpecError("vpa eval needs SUITE and --out (or --make-suite KIND); e.g. vpa eval "
                        "block-wall --cigan runs/cigan --inverse runs/inverse --out "
                        "runs/eval-bw")
    from vpa.act.runs import parse_model_arg
    from vpa.evaluate.run import evaluate

    cigan, inverse, classifier = parse_model_arg(args.model, args.cigan, args.inverse,
                                                 args.classifier)
    values = {"suite": args.suite, "out": args.out, "cigan": cigan or "",
              "inverse": inverse or "", "classifier": classifier or "",
              "goal_inverse": args.goal_inverse or "", "vae": args.vae or "",
              "dataset": args.dataset or "", **flag_values(args, EvalConfig, FLAGS)}
    if args.methods:
        values["methods"] = split_methods(",".join(args.methods))
    if args.no_figure:
        values["figure"] = False
    cfg = EvalConfig.from_dict(values).override(args.set)
    from vpa.parallel import Serial, make_backend

    with make_backend(ray=args.ray) as backend:
        result = evaluate(cfg, progress=None if not args.json else False,
                          backend=None if isinstance(backend, Serial) else backend)
        where = backend.describe()
    if args.json:
        print(json.dumps({"ran": result.ran, "skipped": result.skipped, "cluster": where,
                          "seconds": round(result.seconds, 3),
                          "paths": {k: str(v) for k, v in result.paths.items()},
                          "configurations": result.configurations,
                          "report": result.report.to_dict()}, indent=1))
    else:
        for name, line in result.configurations.items():
            print(f"configuration of {name}: {line}", file=sys.stderr)
        print(result.report.markdown())
        print(f"ran {result.ran} execution(s), {result.skipped} already logged, in "
              f"{result.seconds:.1f} s on {where}", file=sys.stderr)
        for kind, path in result.paths.items():
            print(f"{kind}: {path}", file=sys.stderr)
    return 0
