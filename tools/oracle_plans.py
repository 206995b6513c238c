"""How well the inverse model tracks *true* plans: block waypoints rendered by the simulator.

    python tools/oracle_plans.py --inverse runs/bw-inverse
    python tools/oracle_plans.py --inverse runs/bw-inverse --spacing 0.05,0.1 --steps 1,2,3
    python tools/oracle_plans.py --inverse runs/tb-tracker --suite suites/two-block.json

Separates the two halves of VPA: if the inverse model reaches the goal along a plan of real
frames, a failing VPA run is the generated plan's fault (its images, or waypoints too far
apart), not the controller's. For every task of the block-wall suite the oracle path goes
from the start straight to the goal, or, when the wall is in the way, around the wall's
nearer end (``--clearance`` beyond it). On two-block one block goes straight to its goal, then
the other (the other order when the first would pass through a block); a task where both
orders collide has no oracle path and is counted apart (``no_path``), not as a failure.
Waypoints are spaced at most ``--spacing`` metres (per coordinate on two-block) and rendered
with ``set_state`` + ``observe``. The inverse model then takes ``--steps`` actions
toward each waypoint, exactly as the VPA loop does (no replanning). ``inverse-only`` (the
goal image alone, ``--max-steps`` actions) runs on the same tasks for comparison.

Prints a table (success rate within the suite's threshold, final L2 mean ± std) and JSON.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from typing import Any

import numpy as np
import torch

from vpa.act.control import InverseController
from vpa.act.runs import Models
from vpa.act.task import Task, make_task_env
from vpa.errors import SimError, VpaError
from vpa.evaluate.suites import load_suite, segment_crosses_box, wall_box


def oracle_path(task: Task, env: Any, spacing: float, clearance: float) -> list[np.ndarray]:
    """Block positions from start to goal, around the wall when it is in the way."""
    center, half = wall_box(env)
    start, goal = np.asarray(task.start_state[:2]), np.asarray(task.goal_state[:2])
    corners = [start]
    if segment_crosses_box(start, goal, center, half):
        # pass the wall at its long side's nearer end (the wall's long axis is its larger half)
        axis = int(half[1] > half[0])
        side = 1.0 if (start[axis] + goal[axis]) / 2 >= center[axis] else -1.0
        end = center[axis] + side * (half[axis] + clearance)
        a, b = start.copy(), goal.copy()
        a[axis] = end
        b[axis] = end
        corners += [a, b]
    corners.append(goal)
    path = [start]
    for a, b in itertools.pairwise(corners):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        path += [a + (b - a) * (k / n) for k in range(1, n + 1)]
    return path


def two_block_path(task: Task, env: Any, spacing: float) -> list[np.ndarray] | None:
    """States (4,) from start to goal moving one block at a time in straight hops, or None
    when both orders pass one block through the other (a hop's state is invalid)."""
    start, goal = np.asarray(task.start_state, float), np.asarray(task.goal_state, float)
    for mid in (np.concatenate([goal[:2], start[2:]]), np.concatenate([start[:2], goal[2:]])):
        path = [start]
        for a, b in ((start, mid), (mid, goal)):
            n = max(1, int(np.ceil(np.abs(b - a).max() / spacing)))
            path += [a + (b - a) * (k / n) for k in range(1, n + 1)]
        try:
            for q in path:
                env.set_state(q)
        except SimError:
            continue
        return path
    return None


def run(task: Task, controller_model: Any, mode: str, spacing: float, steps: int,
        max_steps: int, clearance: float) -> float | None:
    """Final distance to the goal of one task tracked by ``mode`` (oracle or inverse-only);
    None when the task has no oracle path."""
    with make_task_env(task) as env:
        ctl = InverseController(controller_model, env.action_names)
        env.set_state(task.goal_state)
        goal_image = env.observe()
        targets = []
        if mode == "oracle":
            if task.domain == "two-block":
                path = two_block_path(task, env, spacing)
                if path is None:
                    return None
            else:
                path = oracle_path(task, env, spacing, clearance)
            for q in path[1:]:
                env.set_state(q)
                targets.append(env.observe())
        else:
            targets = [goal_image] * max_steps
            steps = 1
        env.set_state(task.start_state)
        obs = env.observe()
        for target in targets:
            for _ in range(steps):
                obs = env.step(ctl.act(obs, target))[0]
        return float(env.distance(env.get_state(), task.goal_state))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--inverse", required=True, help="block-wall or two-block inverse-model run")
    ap.add_argument("--suite", default="suites/block-wall.json")
    ap.add_argument("--spacing", default="0.05,0.1", help="waypoint spacings, metres")
    ap.add_argument("--steps", default="1,2", help="inverse-model steps per waypoint")
    ap.add_argument("--max-steps", type=int, default=100, help="inverse-only step budget")
    ap.add_argument("--clearance", type=float, default=0.2,
                    help="how far beyond the wall's end the path passes, metres")
    ap.add_argument("--tasks", type=int, default=0, help="the first N tasks (0: all)")
    ap.add_argument("--json", default="", help="also write the results here")
    args = ap.parse_args(argv)
    try:
        spacings = [float(v) for v in args.spacing.split(",")]
        steps = [int(v) for v in args.steps.split(",")]
    except ValueError as exc:
        ap.error(f"--spacing and --steps are comma-separated numbers ({exc})")
    if min(spacings) <= 0 or min(steps) < 1 or args.max_steps < 1:
        ap.error("--spacing must be > 0 m, --steps and --max-steps >= 1")
    torch.set_num_threads(1)
    try:
        models = Models.load(None, args.inverse)
        suite = load_suite(args.suite)
    except VpaError as exc:
        print(f"oracle_plans: error: {exc}", file=sys.stderr)
        return 2
    if suite.domain not in ("block-wall", "two-block"):
        print(f"oracle_plans: {args.suite} is a {suite.domain} suite; the oracle path is "
              "defined for block-wall and two-block only", file=sys.stderr)
        return 2
    tasks = suite.tasks[: args.tasks] if args.tasks else suite.tasks
    threshold = float(suite.constraints.get("success_threshold_m", 0.5))
    rows = []
    cases = [("inverse-only", 0.0, 1)] + [("oracle", sp, k) for sp in spacings for k in steps]
    for mode, spacing, k in cases:
        got = [run(t, models.inverse, mode, spacing, k, args.max_steps, args.clearance)
               for t in tasks]
        d = np.array([v for v in got if v is not None])
        rows.append({"method": mode, "spacing_m": spacing, "steps_per_waypoint": k,
                     "tasks": len(d), "no_path": len(got) - len(d),
                     "success": float(np.mean(d < threshold)) if len(d) else 0.0,
                     "l2_mean": float(d.mean()) if len(d) else float("nan"),
                     "l2_std": float(d.std()) if len(d) else float("nan")})
    print("| method | spacing (m) | steps/waypoint | tasks (no oracle path) | success | L2 |")
    print("|---|--:|--:|--:|--:|---|")
    for r in rows:
        sp = f"{r['spacing_m']:.3f}" if r["method"] == "oracle" else "—"
        print(f"| {r['method']} | {sp} | {r['steps_per_waypoint']} | {r['tasks']} "
              f"({r['no_path']}) | {r['success']:.0%} | {r['l2_mean']:.3f} ± {r['l2_std']:.3f} |")
    out = {"suite": args.suite, "inverse": args.inverse, "threshold_m": threshold, "rows": rows}
    print(json.dumps(out))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
