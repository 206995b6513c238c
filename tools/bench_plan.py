"""Benchmark planning: time per plan, and batched against unbatched generator calls.

    python tools/bench_plan.py                       # small-preset models, random init
    python tools/bench_plan.py --cigan RUN --classifier RUN   # trained block-wall models
    python tools/bench_plan.py --json bench.json
    python tools/bench_plan.py --speedup-only --repeats 9   # batched vs unbatched alone
    python tools/bench_plan.py --cigan RUN --classifier RUN --graph-dataset DATA  # + graph

Cases (every time is the minimum over ``--repeats`` runs, after one warm-up run):

- ``encode``: start and goal encoded together (restarts × steps, batched).
- ``interpolate``: a block-wall plan with N noise samples × K transitions, decoded in one
  generator call and scored (classifier on every transition, object check on every frame),
  from given encodings; ``plan_total`` adds the encoding.
- ``astar/<domain>``: a latent A* plan (block-wall: 3-channel CIGAN with noise; rope: the
  1-channel CIGAN without noise), lazy classifier pruning, then decoding and scoring. With
  random-init models the start is 0 and the goal at ``--astar-distance`` along a random
  direction (the encoded frames of a random model are all alike); with trained runs the start
  and goal are encoded block-wall frames.
- ``graph build`` / ``graph plan`` (with ``--graph-dataset``, the CIGAN's training data):
  encoding every frame and linking the graph, once (:mod:`vpa.plan.graph`), then a plan: Q's
  means of start and goal, A* over the graph, decoding and scoring.
- ``tracking step`` / ``tracking step, reconstructed``: one inverse-model action toward a
  waypoint (a small-preset inverse model), from the observation, or from G's image of it
  (``reconstruct_observation``: Q's mean, then G), in the same run.
- ``decode batched / unbatched``: the same N·K pairs through G in one call and one call per
  pair, interleaved in the same run; likewise the 50 successor pairs of one A* expansion
  through G and the classifier. The speed-up is the ratio of the two minima; the median of
  the per-round ratios is printed beside it.

Targets (a 2-core CPU): interpolation plan < 0.5 s, A* plan < 5 s, batched ≥ 5×
faster than unbatched.

Where the batched decode goes (small preset, 1 thread, torch.profiler): the five transposed
convolutions are over 80% of it, the two that write 32x32 and 64x64 maps (16 and 6
channels) about 60%. Per image those two run only 1.9x and 1.2x faster at batch 128 than
at batch 1, so batching cannot buy much there: at this size the speed-up stays near 3x,
short of the 5x target. ``--threads 2`` while other jobs keep both cores busy
oversubscribes them and slows the 128 one-pair calls several times over, which inflates
the ratio; compare at 1 thread.

The ``roofline`` line bounds what batching could buy: G's FLOPs per pair (counted with
forward hooks) against this core's float32 matrix-product rate (a 1024² SGEMM, same run).
The batched decode runs at 45–57% of that rate; even at 100% the speed-up over the
unbatched calls would be 5.4–6.3×, so 5× needs the transposed convolutions at ~80–90% of
SGEMM efficiency, which this CPU's kernels do not reach at these channel counts.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from vpa.act.control import InverseController
from vpa.errors import PlanError
from vpa.models.cigan import CIGAN
from vpa.models.classifier import TransitionClassifier
from vpa.models.registry import make_model
from vpa.plan import AStarConfig, EncodeConfig, Encoding, PlanConfig, Planner, PlanResult
from vpa.plan.astar import Prune, search
from vpa.plan.decode import decode_paths, generate_pairs, reconstruct
from vpa.plan.planner import PlannerKind
from vpa.sim import make_env


def timed(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """(min seconds over ``repeats`` runs after a warm-up, the last result)."""
    out = fn()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def interleaved(batched: Callable[[], Any], unbatched: Callable[[], Any],
                repeats: int) -> tuple[float, float, float]:
    """(min batched s, min unbatched s, median per-round ratio), the two timed in turns.

    Interleaving lets both see the same machine load; each round times each once after a
    warm-up call.
    """
    t_b, t_u, ratios = [], [], []
    for _ in range(repeats):
        tb, _ = timed(batched, 1)
        tu, _ = timed(unbatched, 1)
        t_b.append(tb)
        t_u.append(tu)
        ratios.append(tu / tb)
    return min(t_b), min(t_u), float(np.median(ratios))


def generator_flops(g: CIGAN) -> float:
    """FLOPs (2 per multiply-add) of one generated pair: the convolutions and linear layers."""
    macs = 0

    def hook(mod: torch.nn.Module, inp: tuple[torch.Tensor, ...], out: torch.Tensor) -> None:
        nonlocal macs
        w: torch.Tensor = mod.get_parameter("weight")
        if isinstance(mod, torch.nn.ConvTranspose2d):  # every input pixel meets the kernel
            macs += int(inp[0][0].numel()) * int(w[0].numel())
        elif isinstance(mod, torch.nn.Conv2d):  # every output pixel meets the kernel
            macs += int(out[0].numel()) * int(w[0].numel())
        elif isinstance(mod, torch.nn.Linear):
            macs += int(w.numel())

    kinds = (torch.nn.ConvTranspose2d, torch.nn.Conv2d, torch.nn.Linear)
    hooks = [m.register_forward_hook(hook) for m in g.generator.modules()
             if isinstance(m, kinds)]
    s = torch.zeros(1, g.config.s_dim)
    ctx = torch.zeros(1, g.config.channels, 64, 64) if g.config.context else None
    with torch.no_grad():
        g.generate(s, s, torch.zeros(1, g.config.z_dim), ctx)
    for h in hooks:
        h.remove()
    return 2.0 * macs


def sgemm_rate(repeats: int = 5, n: int = 1024) -> float:
    """FLOP/s of an n x n float32 matrix product at the current thread count: the roof."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    best, _ = timed(lambda: a @ b, repeats)
    return 2.0 * n**3 / best


def frames(domain: str, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """A start and a goal frame (and the context) of ``domain``."""
    with make_env(domain) as env:
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        a, b = env.sample_state(rng), env.sample_state(rng)
        env.set_state(b)
        goal = env.observe()
        env.set_state(a)
        return env.observe(), goal, env.context()


def models(args: argparse.Namespace) -> dict[str, Any]:
    """The models to time, by domain: trained runs or random-init small-preset models."""
    torch.manual_seed(0)
    if args.cigan:
        from vpa.train.checkpoint import load_model

        g = load_model(args.cigan)
        c = load_model(args.classifier) if args.classifier else None
        if not isinstance(g, CIGAN) or (c is not None and
                                        not isinstance(c, TransitionClassifier)):
            raise SystemExit("--cigan/--classifier must be CIGAN and classifier runs")
        out: dict[str, Any] = {"block-wall": (g, c, "trained")}
        if args.rope_cigan:
            rg = load_model(args.rope_cigan)
            rc = load_model(args.rope_classifier) if args.rope_classifier else None
            out["rope-static"] = (rg, rc, "trained")
        return out
    return {
        "block-wall": (make_model("cigan", "small", channels=3, z_dim=2).eval(),
                       make_model("classifier", "small", channels=3).eval(), "random-init"),
        "rope-static": (make_model("cigan", "small", channels=1, z_dim=0).eval(),
                        make_model("classifier", "small", channels=1).eval(), "random-init"),
    }


def main() -> None:
    """Run the benchmark, print a table and JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cigan", help="trained block-wall CIGAN run (default: random init)")
    p.add_argument("--classifier", help="trained block-wall classifier run")
    p.add_argument("--rope-cigan", help="trained rope CIGAN run")
    p.add_argument("--rope-classifier", help="trained rope classifier run")
    p.add_argument("--graph-dataset", help="dataset of the trained CIGAN: time the graph "
                   "planner too")
    p.add_argument("--samples", type=int, default=8, help="N noise samples (candidates)")
    p.add_argument("--waypoints", type=int, default=16, help="K transitions")
    p.add_argument("--astar-distance", type=float, default=6.0,
                   help="random-init models: latent distance of the A* goal")
    p.add_argument("--sweep", type=float, nargs="*", default=[3.0, 4.5, 6.0],
                   help="random-init models: A* goal distances to sweep (latent units)")
    p.add_argument("--goal-radius", type=float, default=1.5, help="A* goal radius (paper 1.5)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--device", default="cpu")
    p.add_argument("--json", help="also write the results here")
    p.add_argument("--speedup-only", action="store_true",
                   help="time only batched against unbatched (skip encoding, plans and A*)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    dev = torch.device(args.device)
    by_domain = models(args)
    rows: list[tuple[str, float, str]] = []
    res: dict[str, Any] = {"samples": args.samples, "waypoints": args.waypoints,
                           "threads": args.threads, "device": args.device,
                           "cpu": platform.processor() or platform.machine(), "cases": {}}

    def add(name: str, seconds: float, note: str = "") -> None:
        rows.append((name, seconds, note))
        res["cases"][name] = {"seconds": seconds, "note": note}

    # --- block-wall: encoding, interpolation, batched vs unbatched decoding -------------------
    g, clf, kind = by_domain["block-wall"]
    g, clf = g.to(dev).eval(), clf.to(dev).eval() if clf is not None else None
    res["models"] = {d: v[2] for d, v in by_domain.items()}
    if not args.speedup_only:
        start, goal, _ = frames("block-wall", 0)
        cfg = PlanConfig(samples=args.samples, waypoints=args.waypoints, encode=EncodeConfig())
        planner = Planner(g, cfg, classifier=clf, domain="block-wall")
        t_enc, encs = timed(lambda: planner.encode(np.stack([start, goal])), args.repeats)
        add("encode (start+goal)", t_enc,
            f"{cfg.encode.restarts} restarts x {cfg.encode.steps} steps, batched")
        t_int, r = timed(lambda: planner.plan(start, goal, start_encoding=encs[0],
                                              goal_encoding=encs[1]), args.repeats)
        add("interpolate plan", t_int,
            f"N={args.samples} x K={args.waypoints} decode + classifier + object check")
        res["cases"]["interpolate plan"]["stages"] = r.timings
        t_tot, _ = timed(lambda: planner.plan(start, goal), args.repeats)
        add("interpolate plan_total", t_tot, "with encoding")
        if args.graph_dataset:
            from vpa.data.index import DatasetIndex
            from vpa.plan.graph import GraphConfig, LatentGraph

            graph = LatentGraph.build(g, DatasetIndex.open(args.graph_dataset), GraphConfig())
            add("graph build", graph.build_seconds,
                f"{graph.num_nodes} frames encoded, {graph.num_edges} edges; once per process")
            gcfg = PlanConfig(planner=PlannerKind.GRAPH, samples=args.samples,
                              waypoints=args.waypoints)
            gplanner = Planner(g, gcfg, classifier=clf, domain="block-wall", graph=graph)
            t_g, rg = timed(lambda: gplanner.plan(start, goal), args.repeats)
            add("graph plan", t_g, f"{rg.search['expansions']} expansions, "
                f"{rg.search['nodes']} nodes; with encoding, decode and scoring")

        # One tracking step: the inverse model's action toward a waypoint, from the
        # observation or from G's image of it (reconstruct_observation), same process.
        inv = make_model("inverse", "small", channels=3, head_dims=(2,),
                         action_low=(-0.05, -0.05), action_high=(0.05, 0.05)).to(dev).eval()
        ctl = InverseController(inv, ("dx_m", "dy_m"))
        noise = np.zeros(g.config.z_dim, dtype=np.float32)
        t_act, _ = timed(lambda: [ctl.act(start, goal) for _ in range(20)], args.repeats)
        t_rec, _ = timed(lambda: [ctl.act(reconstruct(g, start, noise), goal)
                                  for _ in range(20)], args.repeats)
        add("tracking step", t_act / 20, "inverse model on (observation, waypoint)")
        add("tracking step, reconstructed", t_rec / 20,
            f"G(z, Q(o), Q(o)) first: {t_rec / t_act:.1f}x the plain step")

    s_dim, z_dim = g.config.s_dim, g.config.z_dim
    paths = torch.randn(args.samples, args.waypoints + 1, s_dim, device=dev)
    zs = torch.randn(args.samples, z_dim, device=dev)
    pairs = args.samples * args.waypoints
    t_b, t_u, med = interleaved(lambda: decode_paths(g, paths, zs),
                                lambda: decode_paths(g, paths, zs, batch_size=1), args.repeats)
    add(f"decode {pairs} pairs, batched", t_b, "one generator call")
    add(f"decode {pairs} pairs, unbatched", t_u,
        f"{pairs} calls; {t_u / t_b:.1f}x slower (median round {med:.1f}x)")
    res["decode_speedup"] = t_u / t_b
    res["decode_speedup_median"] = med
    # The roof: at the core's float32 matrix-product rate, what could batching buy at most?
    flops, roof = generator_flops(g), sgemm_rate()
    res["roofline"] = {
        "mflop_per_pair": flops / 1e6,
        "sgemm_gflops": roof / 1e9,
        "batched_gflops": flops * pairs / t_b / 1e9,
        "unbatched_gflops": flops * pairs / t_u / 1e9,
        "max_speedup_at_sgemm_rate": (t_u / pairs) / (flops / roof),
    }

    if clf is not None:
        s = torch.zeros(1, s_dim, device=dev).expand(50, -1)
        s2 = torch.randn(50, s_dim, device=dev)
        z50 = torch.zeros(50, z_dim, device=dev)

        def expand(bs: int) -> None:
            o, o2 = generate_pairs(g, s, s2, z50, None, bs)
            with torch.no_grad():
                if bs == 0:
                    clf.prob(o, o2)
                else:
                    for i in range(50):
                        clf.prob(o[i:i + 1], o2[i:i + 1])

        e_b, e_u, med = interleaved(lambda: expand(0), lambda: expand(1), args.repeats)
        add("A* expansion, 50 pairs batched", e_b, "G + classifier, one call each")
        add("A* expansion, 50 pairs unbatched", e_u,
            f"{e_u / e_b:.1f}x slower (median round {med:.1f}x)")
        res["expansion_speedup"] = e_u / e_b
        res["expansion_speedup_median"] = med

    # --- A* on block-wall and rope -----------------------------------------------------------
    for domain, (gm, cm, kind) in ({} if args.speedup_only else by_domain).items():
        gm = gm.to(dev).eval()
        cm = cm.to(dev).eval() if cm is not None else None
        # A random classifier scores everything alike (about 0.5 or below): check every
        # transition but prune none, so the timing includes the checks.
        threshold = 0.0 if kind == "random-init" else AStarConfig().prune_threshold
        a_cfg = PlanConfig(planner=PlannerKind.ASTAR, samples=args.samples,
                           astar=AStarConfig(max_seconds=30.0, max_nodes=5000,
                                             prune_threshold=threshold,
                                             goal_radius=args.goal_radius))
        pl = Planner(gm, a_cfg, classifier=cm, domain=domain)
        st, gl, _ = frames(domain, 1)
        if kind == "random-init":
            s0 = np.zeros(gm.config.s_dim, np.float32)
            direction = np.random.default_rng(0).normal(size=gm.config.s_dim)
            s1 = (args.astar_distance * direction / np.linalg.norm(direction)).astype(np.float32)
            e0, e1 = pl.encode(np.stack([st, gl]))
            e0.latent, e1.latent = s0, s1
        else:
            e0, e1 = pl.encode(np.stack([st, gl]))

        def astar_plan(pl: Planner = pl, st: np.ndarray = st, gl: np.ndarray = gl,
                       e0: Encoding = e0, e1: Encoding = e1) -> PlanResult:
            return pl.plan(st, gl, start_encoding=e0, goal_encoding=e1)

        try:
            t_a, ra = timed(astar_plan, args.repeats)
            note = (f"{ra.search['expansions']} expansions, {ra.search['hops']} hops, "
                    f"{ra.search['checked']} pairs checked, {len(ra.candidates)} candidate(s)")
            add(f"astar plan ({domain})", t_a, note)
            res["cases"][f"astar plan ({domain})"]["search"] = ra.search
        except PlanError as exc:  # a failed search is a result here, not a crash
            add(f"astar plan ({domain})", float("nan"), f"failed: {exc}"[:120])

    # --- A* cost against the goal's distance (random-init block-wall, latent units) ----------
    if by_domain["block-wall"][2] == "random-init" and not args.speedup_only:
        g, clf, _ = by_domain["block-wall"]
        direction = torch.as_tensor(np.random.default_rng(0).normal(size=g.config.s_dim),
                                    dtype=torch.float32)
        direction /= direction.norm()
        sweep = []
        for dist in args.sweep:
            for prune in ("lazy", "eager"):
                cfg_s = AStarConfig(prune_threshold=0.0, prune=Prune(prune), max_nodes=5000,
                                    max_seconds=30.0)
                t0 = time.perf_counter()
                try:
                    found = search(g, torch.zeros(g.config.s_dim), dist * direction, cfg_s,
                                   classifier=clf, generator=torch.Generator().manual_seed(0))
                    row = {"distance": dist, "prune": prune, **found.stats()}
                except PlanError as exc:
                    row = {"distance": dist, "prune": prune, "failed": str(exc)[:80],
                           "seconds": time.perf_counter() - t0}
                sweep.append(row)
        res["astar_sweep"] = sweep

    targets = {"interpolate plan": 0.5, "graph plan": 0.5, "astar plan (block-wall)": 5.0,
               "astar plan (rope-static)": 5.0}
    print(f"models: {res['models']}; threads {args.threads}; device {args.device}")
    print(f"{'case':40s} {'seconds':>9s}  {'target':>7s}  note")
    for name, sec, note in rows:
        tgt = targets.get(name)
        mark = "" if tgt is None else (f"<{tgt:g} " + ("ok" if sec < tgt else "MISS"))
        print(f"{name:40s} {sec:9.4f}  {mark:>7s}  {note}")
    for row in res.get("astar_sweep", []):
        what = (f"{row['expansions']} expansions, {row['hops']} hops, {row['checked']} checked"
                if "failed" not in row else row["failed"])
        print(f"  A* goal at {row['distance']:g} ({row['prune']:5s}): "
              f"{row['seconds']:7.3f} s  {what}")
    print(f"batched speed-up: decode {res['decode_speedup']:.1f}x "
          f"(median round {res['decode_speedup_median']:.1f}x)"
          + (f", A* expansion {res['expansion_speedup']:.1f}x "
             f"(median round {res['expansion_speedup_median']:.1f}x)"
             if "expansion_speedup" in res else "") + " (target >= 5x)")
    rl = res["roofline"]
    print(f"roofline: {rl['mflop_per_pair']:.1f} MFLOP per pair; batched decode "
          f"{rl['batched_gflops']:.1f} GFLOP/s, unbatched {rl['unbatched_gflops']:.1f}, "
          f"this core's float32 matrix product {rl['sgemm_gflops']:.1f}: batched runs at "
          f"{rl['batched_gflops'] / rl['sgemm_gflops']:.0%} of it, and even at 100% the "
          f"speed-up could be at most {rl['max_speedup_at_sgemm_rate']:.1f}x")
    text = json.dumps(res, indent=2, default=float)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
