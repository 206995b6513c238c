"""The planner: encode start and goal, search a latent path, decode candidates, score, select.

    planner = Planner(cigan, PlanConfig(planner="astar"), classifier=clf, domain="rope-static")
    result = planner.plan(start_image, goal_image, context=ctx)
    result.plan.images      # (K+1, 64, 64, C) uint8, the imagined observations
    result.plan.latents     # (K+1, S): row 0 the encoded start, row K the encoded goal

Candidates differ by the noise z held along the path (paper, block-wall: "there is some
variability in the quality of generated plans due to the random noise"): candidate 0 takes
the start encoding's z, the others z ~ N(0, I). A model without noise (z_dim = 0, the rope)
has one candidate. The latent path is the interpolation line, or the A* path found once (its
pruning sees pairs drawn with the start's z).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from vpa import domains
from vpa.domains import Palette
from vpa.errors import PlanError
from vpa.images import check_image, to_tensor, to_uint8
from vpa.models.cigan import CIGAN
from vpa.models.classifier import TransitionClassifier
from vpa.plan import score as scoring
from vpa.plan.astar import search
from vpa.plan.config import GRAPH_PLANNERS as GRAPH_PLANNERS  # re-exported
from vpa.plan.config import PLANNERS as PLANNERS  # re-exported
from vpa.plan.config import EncodeConfig
from vpa.plan.config import PlanConfig as PlanConfig  # re-exported
from vpa.plan.config import PlannerKind as PlannerKind  # re-exported
from vpa.plan.config import check_select as check_select  # re-exported
from vpa.plan.decode import decode_paths
from vpa.plan.encode import Encoding, encode
from vpa.plan.graph import GraphPath, LatentGraph
from vpa.plan.interpolate import interpolate


def palette_of(domain: str) -> Palette | None:
    """The colours of ``domain``'s images (None for a domain vpa does not know)."""
    p = domains.find(domain)
    return p.palette if p is not None else None


@dataclass
class Candidate:
    """One decoded plan.

    Attributes:
        latents: (K+1, S) float32 latent path.
        images: (K+1, H, W, C) uint8 imagined observations; 0 is the start as the model sees it.
        noise: (Z,) the z it was decoded with.
        classifier: (K,) c per transition (zeros without a classifier).
        objects: (K,) f per transition.
        transitions: (K,) autoselect score per transition.
        scores: ``score`` (mean autoselect score), ``classifier`` (mean c), ``objects``
            (share of transitions passing the object check), ``latent_length`` (path length).
    """

    latents: np.ndarray
    images: np.ndarray
    noise: np.ndarray
    classifier: np.ndarray
    objects: np.ndarray
    transitions: np.ndarray
    scores: dict[str, float]

    @property
    def waypoints(self) -> int:
        """Number of transitions K."""
        return len(self.latents) - 1


@dataclass
class PlanResult:
    """The candidates of one planning call and the one selected.

    Attributes:
        candidates: every decoded plan, in sample order.
        chosen: index of the selected candidate.
        start: the start's encoding.
        goal: the goal's encoding.
        planner: ``interpolate``, ``astar``, ``graph`` or ``graph-frames``.
        search: A* counters (empty for interpolation).
        timings: seconds per stage (``encode``, ``search``, ``decode``, ``score``, ``total``).
    """

    candidates: list[Candidate]
    chosen: int
    start: Encoding
    goal: Encoding
    planner: str
    search: dict[str, float | int] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def plan(self) -> Candidate:
        """The selected candidate."""
        return self.candidates[self.chosen]


class Planner:
    """Makes plans with one CIGAN (and optionally a transition classifier).

    Args:
        cigan: the generative model; put in eval mode (BatchNorm running statistics).
        config: the plan settings.
        classifier: the transition classifier (A* pruning and the score's c), or None.
        domain: the domain name (its palette for the object check).
        graph: the encoded recorded frames (``planner="graph"`` needs it).

    Raises:
        PlanError: the classifier's image channels differ from the CIGAN's, or the graph
            planner has no graph.
    """

    def __init__(self, cigan: CIGAN, config: PlanConfig | None = None, *,
                 classifier: TransitionClassifier | None = None, domain: str = "",
                 graph: LatentGraph | None = None) -> None:
        self.cigan = cigan.eval()
        self.graph = graph
        self._blocked: dict[bytes, np.ndarray] = {}
        self.classifier = classifier.eval() if classifier is not None else None
        self.config = (config or PlanConfig()).for_domain(domain)
        self.domain = domain
        self.palette = palette_of(domain)
        self.device = next(cigan.parameters()).device
        if classifier is not None and classifier.config.channels != cigan.config.channels:
            raise PlanError(f"the classifier reads {classifier.config.channels}-channel images, "
                            f"the CIGAN makes {cigan.config.channels}; use models of one domain")
        if self.config.planner in GRAPH_PLANNERS and graph is None:
            raise PlanError("the graph planner needs the encoded recorded frames "
                            "(vpa.plan.graph.LatentGraph); build it from the CIGAN's dataset")

    @property
    def channels(self) -> int:
        """Image channels of the model."""
        return self.cigan.config.channels

    def _generator(self, seed: int) -> torch.Generator:
        return torch.Generator(device=self.device).manual_seed(int(seed))

    def encode(self, images: np.ndarray, context: np.ndarray | None = None,
               seed: int | None = None) -> list[Encoding]:
        """Encode uint8 (B, 64, 64, C) images (see :func:`vpa.plan.encode.encode`)."""
        ctx = self._context(context)
        gen = self._generator(self.config.seed if seed is None else seed)
        return encode(self.cigan, np.asarray(images), context=ctx, config=self.config.encode,
                      generator=gen)

    def _context(self, context: np.ndarray | None) -> np.ndarray | None:
        if not self.cigan.config.context:
            return None  # a plain CIGAN ignores the scene's context image
        if context is None:
            raise PlanError("this CIGAN is context-conditional (C3IGAN): give the context "
                            "image (the obstacles alone), e.g. --context or an EPISODE start")
        return check_image(context, self.channels, "context")

    def plan(self, start: np.ndarray, goal: np.ndarray, *, context: np.ndarray | None = None,
             start_encoding: Encoding | None = None, goal_encoding: Encoding | None = None,
             waypoints: int | None = None, seed: int | None = None) -> PlanResult:
        """Plan from ``start`` to ``goal`` (uint8 64×64 images).

        Args:
            start: the current observation.
            goal: the goal observation.
            context: the obstacles alone (required by a C3IGAN, ignored otherwise).
            start_encoding: reuse this encoding of ``start`` instead of encoding it.
            goal_encoding: reuse this encoding of ``goal`` (replanning keeps the goal's).
            waypoints: K for interpolation (default ``config.waypoints``).
            seed: overrides ``config.seed`` (replans use a fresh seed each).

        Returns:
            The candidates and the selected plan.

        Raises:
            PlanError: bad images, a missing context, or A* found no plan.
        """
        start = check_image(start, self.channels, "start image")
        goal = check_image(goal, self.channels, "goal image")
        ctx_img = self._context(context)
        return self._plan(start, goal, ctx_img, start_encoding, goal_encoding, waypoints,
                          self.config.seed if seed is None else seed)

    def _plan(self, start: np.ndarray, goal: np.ndarray, ctx_img: np.ndarray | None,
              start_encoding: Encoding | None, goal_encoding: Encoding | None,
              waypoints: int | None, seed: int) -> PlanResult:
        cfg = self.config
        t0 = time.perf_counter()
        ctx = None if ctx_img is None else to_tensor(ctx_img, self.device)  # (1, C, 64, 64)
        gen = self._generator(seed)
        todo = [img for img, enc in ((start, start_encoding), (goal, goal_encoding))
                if enc is None]
        # The graph's nodes are Q's means, so its start and goal are too (an optimised
        # encoding lands elsewhere among them).
        enc_cfg = (EncodeConfig(restarts=1, steps=0) if cfg.planner in GRAPH_PLANNERS
                   else cfg.encode)
        found = encode(self.cigan, np.stack(todo), context=ctx_img, config=enc_cfg,
                       generator=gen) if todo else []
        s_enc = start_encoding if start_encoding is not None else found.pop(0)
        g_enc = goal_encoding if goal_encoding is not None else found.pop(0)
        t_enc = time.perf_counter()

        s0 = torch.as_tensor(s_enc.latent, device=self.device)
        s1 = torch.as_tensor(g_enc.latent, device=self.device)
        z0 = torch.as_tensor(s_enc.noise, device=self.device)
        stats: dict[str, float | int] = {}
        if cfg.planner == "astar":
            found_path = search(self.cigan, s0, s1, cfg.astar, classifier=self.classifier,
                                context=ctx, noise=z0, generator=gen)
            path = torch.as_tensor(found_path.latents, device=self.device)
            stats = found_path.stats()
        elif cfg.planner in GRAPH_PLANNERS:
            k = cfg.waypoints if waypoints is None else waypoints
            g_path, pick, stats = self._graph_search(s_enc, g_enc, start, goal, ctx_img, k,
                                                     redraw=cfg.planner == "graph")
            path = torch.as_tensor(g_path.latents[pick], device=self.device)
            if cfg.planner == "graph-frames":
                return self._recorded(g_path.nodes, pick, path, start, goal, s_enc, g_enc,
                                      stats, t0, t_enc)
        else:
            path = interpolate(s0, s1, cfg.waypoints if waypoints is None else waypoints)
        t_search = time.perf_counter()

        z_dim = self.cigan.config.z_dim
        n = cfg.samples if z_dim > 0 else 1
        z = torch.randn(n, z_dim, generator=gen, device=self.device)  # (N, Z)
        z[0] = z0
        paths = path[None].expand(n, -1, -1).contiguous()  # (N, K+1, S)
        frames = decode_paths(self.cigan, paths, z, ctx, batch_size=cfg.batch_size)
        t_dec = time.perf_counter()

        candidates = self._score(paths, frames, z, start)
        t_score = time.perf_counter()
        try:
            chosen = scoring.select(np.array([c.scores["score"] for c in candidates]),
                                    cfg.select)
        except ValueError as exc:
            raise PlanError(str(exc)) from exc
        return PlanResult(candidates=candidates, chosen=chosen, start=s_enc, goal=g_enc,
                          planner=cfg.planner, search=stats,
                          timings=_timings(t0, t_enc, t_search, t_dec, t_score))

    def _graph_search(self, s_enc: Encoding, g_enc: Encoding, start: np.ndarray,
                      goal: np.ndarray, ctx_img: np.ndarray | None, k: int, redraw: bool
                      ) -> tuple[GraphPath, np.ndarray, dict[str, float | int]]:
        """The graph path and its picked waypoints, with the redraw check when it is on.

        Redraw check (``graph.redraw_retries`` > 0, decoded plans only): the path's waypoints
        are decoded with the start's z and each image compared with the frame it stands for
        (a node's recorded frame; the real start and goal at the ends) and with the real
        start (objects keep their size along a plan). A node whose image
        fails is avoided and the search runs again; a failing start or goal image blames the
        node next to it. The attempt with the fewest failing images is returned. With a
        context image, nodes whose recorded object lies on its obstacles are avoided from the
        start (:func:`vpa.plan.score.on_obstacles`).
        """
        assert self.graph is not None
        gcfg = self.config.graph
        retries = (gcfg.redraw_retries or 0) if redraw else 0
        avoid = np.zeros(self.graph.num_nodes, dtype=bool) if retries else None
        blocked = 0
        if avoid is not None and ctx_img is not None:
            avoid |= self._blocked_nodes(ctx_img)
            blocked = int(avoid.sum())
        ctx = None if ctx_img is None else to_tensor(ctx_img, self.device)
        best: tuple[int, GraphPath, np.ndarray] | None = None
        attempts = 0
        for _ in range(retries + 1):
            g_path = self.graph.search(s_enc.latent, g_enc.latent, connect=gcfg.connect,
                                       relaxation=gcfg.relaxation, avoid=avoid)
            pick = even_waypoints(g_path.latents, k)
            attempts += 1
            if avoid is None:
                return g_path, pick, g_path.stats()
            failing, bad = self._redraw_failures(g_path, pick, s_enc, start, goal, ctx)
            if best is None or failing < best[0]:
                best = (failing, g_path, pick)
            fresh = [b for b in bad if not avoid[b]]
            if not failing or not fresh:
                break
            avoid[fresh] = True
        assert best is not None
        failures, g_path, pick = best
        return g_path, pick, {**g_path.stats(), "redraw_attempts": attempts,
                              "redraw_failures": failures, "blocked_nodes": blocked}

    def _blocked_nodes(self, ctx_img: np.ndarray) -> np.ndarray:
        """(N,) bool: the graph nodes whose recorded object lies on the context's obstacles
        (kept per context image, since the planner replans in one scene)."""
        assert self.graph is not None and self.graph.frames is not None
        palette = self.palette
        if palette is None or not palette.obstacles:
            return np.zeros(self.graph.num_nodes, dtype=bool)
        key = np.ascontiguousarray(ctx_img).tobytes()
        if key not in self._blocked:
            self._blocked = {key: scoring.on_obstacles(self.graph.frames, ctx_img, palette,
                                                       rows=self.graph.rows)}
        return self._blocked[key]

    def _redraw_failures(self, g_path: GraphPath, pick: np.ndarray, s_enc: Encoding,
                         start: np.ndarray, goal: np.ndarray, ctx: torch.Tensor | None
                         ) -> tuple[int, list[int]]:
        """How many waypoint images fail the redraw check, and the graph node ids blamed."""
        assert self.graph is not None
        lat = torch.as_tensor(g_path.latents[pick], device=self.device)[None]  # (1, K+1, S)
        z = torch.as_tensor(s_enc.noise, device=self.device)[None]  # (1, Z)
        images = to_uint8(decode_paths(self.cigan, lat, z, ctx)[0])  # (K+1, 64, 64, C)
        last = len(g_path.latents) - 1
        refs = [start if p == 0 else goal if p == last
                else self.graph.frame(int(g_path.nodes[p - 1])) for p in pick.tolist()]
        palette = self.palette
        ok = scoring.redraw_checks(images, np.stack([np.asarray(r).reshape(images.shape[1:])
                                                     for r in refs]), palette)
        # objects keep their size along a plan (rigid blocks; the rope, unless it folds):
        # each image also against the real start
        ok &= scoring.redraw_checks(images, np.broadcast_to(
            np.asarray(start).reshape(images.shape[1:]), images.shape), palette)
        blamed: list[int] = []
        for i in np.flatnonzero(~ok).tolist():
            p = int(pick[i])
            if p == 0 and len(pick) > 2:  # the start: blame the next node
                p = int(pick[1])
            elif p == last and len(pick) > 2:  # the goal: blame the node before it
                p = int(pick[-2])
            if 0 < p < last:
                node = int(g_path.node_ids[p - 1])
                if node not in blamed:
                    blamed.append(node)
        return int((~ok).sum()), blamed

    def _recorded(self, nodes: np.ndarray, pick: np.ndarray, path: torch.Tensor,
                  start: np.ndarray, goal: np.ndarray, s_enc: Encoding, g_enc: Encoding,
                  stats: dict[str, float | int], t0: float, t_enc: float) -> PlanResult:
        """``graph-frames``: one candidate whose images are the recorded frames at the nodes
        (the real start and goal at the ends), scored like a decoded plan."""
        assert self.graph is not None
        if self.cigan.config.context:
            raise PlanError("planner graph-frames shows recorded frames, whose obstacles differ "
                            "from this scene's (a C3IGAN's data); use planner graph")
        if self.config.select.startswith("index:") and self.config.select != "index:0":
            raise PlanError(f"select {self.config.select}: planner graph-frames makes one "
                            "candidate (index:0)")
        t_search = time.perf_counter()
        last = len(nodes) + 1  # path points: start, the nodes, goal
        images = np.stack([start if i == 0 else goal if i == last
                           else self.graph.frame(int(nodes[i - 1])) for i in pick])
        frames = to_tensor(images, self.device)[None]  # (1, K+1, C, 64, 64)
        z = torch.zeros(1, self.cigan.config.z_dim, device=self.device)
        t_dec = time.perf_counter()
        candidates = self._score(path[None], frames, z, start)
        return PlanResult(candidates=candidates, chosen=0, start=s_enc, goal=g_enc,
                          planner="graph-frames", search=stats,
                          timings=_timings(t0, t_enc, t_search, t_dec, time.perf_counter()))

    def _score(self, paths: torch.Tensor, frames: torch.Tensor, z: torch.Tensor,
               start: np.ndarray) -> list[Candidate]:
        """Autoselect scores of decoded plans: frames (N, K+1, C, 64, 64) in [-1, 1]."""
        cfg = self.config
        n, k1 = frames.shape[:2]
        k = k1 - 1
        if self.classifier is not None:
            with torch.no_grad():
                a = frames[:, :-1].reshape(n * k, *frames.shape[2:])  # (N·K, C, 64, 64)
                b = frames[:, 1:].reshape(n * k, *frames.shape[2:])
                c = self.classifier.prob(a, b).view(n, k).cpu().numpy().astype(np.float64)
        else:
            c = np.zeros((n, k))
        images = to_uint8(frames.reshape(n * k1, *frames.shape[2:]))
        images = images.reshape(n, k1, *images.shape[1:])  # (N, K+1, 64, 64, C)
        palette, expected = scoring.expected_objects(self.palette, start, cfg.min_object_px)
        f = scoring.object_checks(images, palette, expected, cfg.min_object_px)  # (N, K)
        per = scoring.transition_scores(c, f, cfg.alpha, cfg.beta)  # (N, K)
        lat = paths.cpu().numpy().astype(np.float32)
        length = float(np.linalg.norm(np.diff(lat[0], axis=0), axis=1).sum())
        out = []
        for i in range(n):
            out.append(Candidate(
                latents=lat[i], images=images[i], noise=z[i].cpu().numpy().astype(np.float32),
                classifier=c[i], objects=f[i], transitions=per[i],
                scores={"score": float(per[i].mean()), "classifier": float(c[i].mean()),
                        "objects": float(f[i].mean()), "latent_length": length}))
        return out


def _timings(t0: float, t_enc: float, t_search: float, t_dec: float, t_score: float
             ) -> dict[str, float]:
    """Seconds per planning stage from the stages' end times."""
    return {"encode": t_enc - t0, "search": t_search - t_enc, "decode": t_dec - t_search,
            "score": t_score - t_dec, "total": t_score - t0}


def even_waypoints(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of at most k+1 of a path's points (M, S), first and last kept, evenly spaced
    by length.

    Each pick is the path point nearest to i/k of the path's length, so every waypoint stays a
    node of the path (a recorded frame's encoding); repeats collapse, so a short path keeps
    fewer than k+1.
    """
    if len(points) <= k + 1:
        return np.arange(len(points))
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    at = np.linspace(0.0, arc[-1], k + 1)
    pick = np.abs(arc[None, :] - at[:, None]).argmin(axis=1)  # (k+1,)
    pick[0], pick[-1] = 0, len(points) - 1
    return np.unique(pick)
