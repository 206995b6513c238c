"""Does the tracker push the block toward the plan's waypoints? Read from block executions.

    python tools/tracking_probe.py runs/eval-bw --method vpa+graph+final --inverse runs/bw-inverse
    python tools/tracking_probe.py runs/eval-bw-tracker --method vpa+graph+final \\
        --inverse runs/bw-tracker --cigan runs/bw-cigan --reconstruct

For every waypoint an execution tracked (waypoint k+1 of its first plan, at the step where
tracking it began: k · ``steps_per_waypoint``), the probe asks the inverse model for its
action from the logged observation toward the waypoint image. It compares the action's sign,
per axis, with the direction from the block's position in the observation to its position
in the waypoint image. The positions are the centroids of the block's colour. As a reference
it asks the same toward the *real* observation ``steps_per_waypoint`` steps later, whose
direction is known the same way. Axes where the block moves less than ``--min-px`` pixels
are left out.

On two-block the block meant is the one whose centroid moves most; the probe also reports
how often the action's ``block`` is that one (which block), and the direction on the
moved block's axes.

``--reconstruct`` gives the model G(z, Q(o), Q(o)) (the plan's z) instead of the observation,
as ``reconstruct_observation`` does. Block-wall and two-block are supported (block colours).

Prints a table (the share of axes where the action points the right way, toward imagined
waypoints and toward real frames, overall and in failed executions; on two-block also the
share of right blocks) and JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vpa.act.control import InverseController
from vpa.act.runs import Models
from vpa.constants import TOPIC_PLAN_IMAGE
from vpa.errors import VpaError
from vpa.evaluate.executions import read_outcome
from vpa.evaluate.report import executions_folder
from vpa.log import EpisodeReader
from vpa.log.dataset import list_episodes
from vpa.plan.decode import reconstruct
from vpa.sim.block_wall import BLOCK_RGB
from vpa.sim.two_block import BLOCK_RGBS as TWO_BLOCK_RGBS

PALETTES: dict[str, tuple[tuple[int, int, int], ...]] = {
    "block-wall": (BLOCK_RGB,), "two-block": tuple(TWO_BLOCK_RGBS)}
"""The blocks' colours per domain, in block-index order (two-block's ``block`` action)."""


def block_centroid(image: np.ndarray, rgb: tuple[int, int, int] = BLOCK_RGB,
                   tolerance: int = 60) -> np.ndarray | None:
    """(x, y) pixel centroid of one colour in an (H, W, 3) image, or None."""
    diff = np.abs(image.astype(np.int32) - np.asarray(rgb, dtype=np.int32)).max(axis=2)
    ys, xs = np.nonzero(diff <= tolerance)
    if len(xs) == 0:
        return None
    return np.array([xs.mean(), ys.mean()])


def agreement(action: np.ndarray, moved_px: np.ndarray, min_px: float) -> list[bool]:
    """Per axis the block moves at least ``min_px``: does the action (dx, dy) point the same
    way? Image x grows with the env's x, image y shrinks with the env's y (rows go down)."""
    want = np.array([moved_px[0], -moved_px[1]])
    return [bool(np.sign(action[i]) == np.sign(want[i])) for i in range(2)
            if abs(want[i]) >= min_px]


def compare(action: np.ndarray, before: np.ndarray, after: np.ndarray, palette: Any,
            min_px: float) -> tuple[list[bool], list[bool]]:
    """(direction agreements, which-block agreement) of an action taking ``before`` toward
    ``after``; the block meant is the one whose centroid moves most."""
    moves = []
    for rgb in palette:
        a, b = block_centroid(before, rgb), block_centroid(after, rgb)
        moves.append(None if a is None or b is None else b - a)
    sizes = [-1.0 if m is None else float(np.abs(m).max()) for m in moves]
    meant = int(np.argmax(sizes))
    if sizes[meant] < min_px:
        return [], []
    move = moves[meant]
    assert move is not None
    if len(palette) == 1:
        return agreement(action, move, min_px), []
    return agreement(action[1:], move, min_px), [round(float(action[0])) == meant]


def probe_episode(path: Path, controller: InverseController, cigan: Any, reconstruct_obs: bool,
                  min_px: float, palette: Any) -> dict[str, list[bool]]:
    """Agreements toward imagined waypoints and toward real frames, for one execution."""
    ep = EpisodeReader(path)
    out: dict[str, list[bool]] = {"imagined": [], "real": [], "imagined_block": [],
                                  "real_block": []}
    replans = [e for e in ep.events() if e.kind == "replan"]
    if not replans:
        return out
    first = replans[0]
    spw = int(first.detail.get("steps_per_waypoint", 1))
    plan_steps, plan = ep.frames(TOPIC_PLAN_IMAGE)
    plan = plan[plan_steps == first.step]  # the first plan's waypoints
    _, obs = ep.frames()
    context = ep.context()
    if reconstruct_obs and "noise" not in first.detail:
        raise VpaError(f"{path}: its replan event does not log the plan's noise (an execution "
                       "older than the probe); --reconstruct needs it")
    noise = np.asarray(first.detail.get("noise", []), dtype=np.float32)
    for k in range(len(plan) - 1):
        t = k * spw
        if t + spw >= len(obs):
            break
        seen = reconstruct(cigan, obs[t], noise, context) if reconstruct_obs else obs[t]
        for kind, target in (("imagined", plan[k + 1]), ("real", obs[t + spw])):
            given = seen if kind == "imagined" else obs[t]
            axes, block = compare(controller.act(given, target), obs[t], target, palette,
                                  min_px)
            out[kind] += axes
            out[f"{kind}_block"] += block
    return out


def probe(run: Path, method: str, inverse: str, cigan: str | None, reconstruct_obs: bool,
          min_px: float) -> dict[str, Any]:
    """Probe every execution of ``method`` in an evaluation run folder."""
    models = Models.load(cigan, inverse)
    if reconstruct_obs and models.cigan is None:
        raise VpaError("--reconstruct needs --cigan RUN (the CIGAN that drew the plans)")
    keys = ("imagined", "imagined_failed", "real", "imagined_block", "real_block")
    rows: dict[str, list[bool]] = {k: [] for k in keys}
    episodes = 0
    for path in list_episodes(executions_folder(run)):
        o = read_outcome(path)
        if o.label != method:
            continue
        if o.domain not in PALETTES:
            raise VpaError(f"{path}: a {o.domain} execution; the probe reads "
                           f"{' and '.join(PALETTES)}")
        controller = InverseController(models.inverse, EpisodeReader(path).facts.action_names)
        got = probe_episode(path, controller, models.cigan, reconstruct_obs, min_px,
                            PALETTES[o.domain])
        for k in ("imagined", "real", "imagined_block", "real_block"):
            rows[k] += got[k]
        if not o.success:
            rows["imagined_failed"] += got["imagined"]
        episodes += 1
    if not episodes:
        raise VpaError(f"{run}: no execution of method {method!r}; `vpa report {run}` lists "
                       "the labels")
    share = {k: (float(np.mean(v)) if v else float("nan"), len(v)) for k, v in rows.items()}
    return {"run": str(run), "method": method, "inverse": inverse, "cigan": cigan or "",
            "reconstruct": reconstruct_obs, "episodes": episodes,
            "agreement": {k: {"share": s, "axes": n} for k, (s, n) in share.items()}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", type=Path, help="a `vpa eval` run folder (block-wall, two-block)")
    p.add_argument("--method", default="vpa+graph+final", help="the method label to probe")
    p.add_argument("--inverse", required=True, help="the inverse-model run to ask")
    p.add_argument("--cigan", help="the CIGAN run (with --reconstruct)")
    p.add_argument("--reconstruct", action="store_true",
                   help="give the model G(z, Q(o), Q(o)) instead of the observation")
    p.add_argument("--min-px", type=float, default=1.0,
                   help="leave out axes where the block moves less (pixels)")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        result = probe(args.run, args.method, args.inverse, args.cigan, args.reconstruct,
                       args.min_px)
    except (VpaError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    a = result["agreement"]
    print(f"{result['episodes']} executions of {result['method']} in {result['run']}; "
          f"inverse {result['inverse']}{' on G(z, Q(o), Q(o))' if args.reconstruct else ''}")
    print("| action points toward | share of axes | axes |")
    print("|---|--:|--:|")
    for key, label in (("imagined", "the imagined waypoint"),
                       ("imagined_failed", "the imagined waypoint, failed executions"),
                       ("real", "the real frame steps_per_waypoint later"),
                       ("imagined_block", "the imagined waypoint's block (which block)"),
                       ("real_block", "the real frame's block (which block)")):
        if a[key]["axes"]:
            print(f"| {label} | {a[key]['share']:.2f} | {a[key]['axes']} |")
    print(json.dumps(result, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
