"""``vpa plan --model RUN --start IMG|EPISODE[:STEP] --goal ... --out plan.mcap``.

Imagines a plan and writes it as a plan file (an execution-stream episode, see
:mod:`vpa.plan.plan_log`) to review with ``vpa replay plan.mcap`` before anything moves, then
to execute with ``vpa act --plan plan.mcap``.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from vpa.act.config import ActConfig
from vpa.cli._options import add_flags, add_set, flag_values
from vpa.config import Compute
from vpa.plan.config import PlanConfig

NAME = "plan"
HELP = "imagine a visual plan from a start to a goal image and write it as plan.mcap"

PLAN_FLAGS = ("planner", "waypoints", "samples", "select", "seed")
BEST_PLAN = ActConfig().plan
"""The plan settings ``vpa act`` plans with by default (the best measured)."""


def parse_params(items: list[str], flag: str) -> dict[str, Any]:
    """``KEY=VALUE`` items (a TOML literal value, as ``--set``) → a flat dict.

    Raises:
        SpecError: an item is not KEY=VALUE.
    """
    from vpa.config import parse_value
    from vpa.errors import SpecError

    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise SpecError(f"{flag} {item!r}: expected KEY=VALUE, e.g. {flag} wall=random")
        out[key.strip()] = parse_value(text.strip())
    return out


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """``--model`` and the per-role flags (shared with ``vpa act``)."""
    p.add_argument("--model", metavar="CIGAN[,INVERSE[,CLASSIFIER]]",
                   help="run directories in the order CIGAN,INVERSE,CLASSIFIER (entries may be "
                        "empty: ',INV' for the inverse model alone)")
    p.add_argument("--cigan", help="CIGAN run directory (overrides --model's first entry)")
    p.add_argument("--inverse", help="inverse-model run directory")
    p.add_argument("--classifier", help="transition-classifier run directory")
    add_flags(p, Compute, ("device", "threads"))


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``vpa plan``."""
    add_model_arguments(p)
    p.add_argument("--start", required=True, metavar="IMG|EPISODE[:STEP]",
                   help="start image, or an episode frame (default: its first)")
    p.add_argument("--goal", required=True, metavar="IMG|EPISODE[:STEP]",
                   help="goal image, or an episode frame (default: its last)")
    p.add_argument("--context", metavar="IMG", help="obstacles-only image (C3IGAN) when the "
                   "start is an image file")
    p.add_argument("--out", required=True, help="the plan file to write, NAME.mcap")
    p.add_argument("--domain", default="", help="domain name (default: the start episode's "
                   "or the CIGAN's training domain)")
    add_flags(p, PlanConfig, PLAN_FLAGS,
              defaults={"planner": f"{BEST_PLAN.planner} (the best measured)"})
    add_set(p, "astar.max_nodes=200 --set encode.restarts=16 --set graph.redraw_retries=20",
            "PlanConfig field")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    """Run ``vpa plan``."""
    import torch

    from vpa.act.runs import Models, parse_model_arg, run_provenance
    from vpa.errors import ModelError, PlanError
    from vpa.plan.plan_log import write_plan_file
    from vpa.plan.planner import GRAPH_PLANNERS, Planner
    from vpa.plan.start_goal import load_image_source

    config = BEST_PLAN.replace(**flag_values(args, PlanConfig, PLAN_FLAGS)).override(args.set)
    compute = Compute.from_dict(flag_values(args, Compute))
    if compute.threads:
        torch.set_num_threads(compute.threads)
    cigan_run, inverse_run, classifier_run = parse_model_arg(args.model, args.cigan,
                                                             args.inverse, args.classifier)
    if not cigan_run:
        raise ModelError("vpa plan needs a CIGAN run: --model CIGAN_RUN[,INVERSE,CLASSIFIER]")
    if inverse_run:
        models = Models.load(cigan_run, inverse_run, classifier_run, device=compute.torch_device)
        cigan, classifier, prov = models.cigan, models.classifier, models.provenance
    else:
        cigan, classifier = _load_planning(cigan_run, classifier_run, compute.torch_device)
        prov = {role: run_provenance(r) for role, r in
                (("cigan", cigan_run), ("classifier", classifier_run)) if r}
    if cigan is None:
        raise ModelError(f"{cigan_run}: no CIGAN loaded")
    start = load_image_source(args.start)
    goal = load_image_source(args.goal, default_last=True)
    context = start.context
    if args.context:
        context = load_image_source(args.context).image
    domain = args.domain or start.domain or goal.domain or prov["cigan"].get("domain", "")
    if start.domain and args.domain and start.domain != args.domain:
        raise PlanError(f"--domain {args.domain} but the start episode is {start.domain}")
    graph = None
    if config.planner in GRAPH_PLANNERS:
        from vpa.plan.graph import graph_for_run

        graph = graph_for_run(cigan, config.graph, prov["cigan"].get("dataset", ""),
                              prov["cigan"].get("path") or None)
    planner = Planner(cigan, config, classifier=classifier, domain=domain, graph=graph)
    result = planner.plan(start.image, goal.image, context=context)
    ctx_used = context if cigan.config.context else None
    path = write_plan_file(args.out, result, planner.config, start=start, goal=goal,
                           context=ctx_used, domain=domain, models=prov)
    summary = _summary(path, result, start, goal, domain)
    if args.json:
        print(json.dumps(summary, indent=2, sort_keys=True))
    else:
        p = result.plan
        print(f"plan ({result.planner}, {p.waypoints} transitions, candidate {result.chosen} of "
              f"{len(result.candidates)}) → {path}")
        print("scores: " + ", ".join(f"{k}={v:.3g}" for k, v in p.scores.items()))
        print(f"encoding error (mean |pixel|, 0..1): start {result.start.error:.4f}, goal "
              f"{result.goal.error:.4f}; {result.timings['total']:.2f} s")
        print(f"look at it: vpa replay {path} --spawn")
        if start.state is not None and goal.state is not None:
            print(f"execute it: vpa act --plan {path} --domain {domain} --model ,INVERSE_RUN "
                  "--out runs/act")
    return 0


def _load_planning(cigan_run: str, classifier_run: str | None, device: str) -> tuple[Any, Any]:
    """The CIGAN and classifier alone (no inverse model: planning only)."""
    from vpa.errors import ModelError
    from vpa.models.cigan import CIGAN
    from vpa.models.classifier import TransitionClassifier
    from vpa.train.checkpoint import load_model

    cigan = load_model(cigan_run, map_location=device)
    if not isinstance(cigan, CIGAN):
        raise ModelError(f"{cigan_run}: holds a {type(cigan).__name__}, not a CIGAN")
    classifier = load_model(classifier_run, map_location=device) if classifier_run else None
    if classifier is not None and not isinstance(classifier, TransitionClassifier):
        raise ModelError(f"{classifier_run}: holds a {type(classifier).__name__}, not a "
                         "TransitionClassifier")
    return cigan.eval(), classifier.eval() if classifier is not None else None


def _summary(path: Any, result: Any, start: Any, goal: Any, domain: str) -> dict[str, Any]:
    return {"path": str(path), "domain": domain, "planner": result.planner,
            "chosen": result.chosen, "candidates": len(result.candidates),
            "waypoints": result.plan.waypoints, "scores": result.plan.scores,
            "candidate_scores": [c.scores for c in result.candidates],
            "encode_error": {"start": result.start.error, "goal": result.goal.error},
            "search": result.search, "timings": result.timings,
            "start": start.describe(), "goal": goal.describe()}

