"""The planner's settings: plain data, importable without torch (the command line reads
them for its flags).

    PlanConfig(planner="graph", samples=4, graph=GraphConfig(redraw_retries=20))
    PlanConfig().override(["astar.max_nodes=200", "encode.restarts=16"])

Each is re-exported by the module that uses it (:mod:`vpa.plan.encode`,
:mod:`vpa.plan.astar`, :mod:`vpa.plan.graph`, :mod:`vpa.plan.planner`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from vpa import domains
from vpa.config import Config, bounded

ALPHA = 3.0
"""α of the autoselect score (paper: 3)."""
BETA = 1.0
"""β of the autoselect score (paper: 1)."""
MIN_AREA_PX = 6
"""Components smaller than this are not objects (the object check)."""


class EncodeInit(enum.StrEnum):
    """Where the encoder's restarts start."""

    Q = "q"
    PRIOR = "prior"



@dataclass(frozen=True)
class EncodeConfig(Config):
    """How images are encoded.

    Attributes:
        restarts: R, optimisation starts per image (batched: B·R generator rows per step).
        steps: Adam iterations.
        lr: Adam learning rate on (s, z).
        init: ``q`` (restart 0 at Q(s|o), the rest jittered around it) or ``prior``
            (N(0, I) samples).
        jitter: std of the jitter added to Q's mean for restarts 1..R-1.
    """

    restarts: int = bounded(8, ge=1)
    steps: int = bounded(30, ge=0)
    lr: float = bounded(0.05, gt=0.0)
    init: EncodeInit = EncodeInit.Q
    jitter: float = bounded(0.5, ge=0.0)


class Prune(enum.StrEnum):
    """When A* checks a transition with the classifier (the same path either way)."""

    LAZY = "lazy"
    EAGER = "eager"



@dataclass(frozen=True)
class AStarConfig(Config):
    """Settings of the latent A* search.

    Attributes:
        relaxation: λ in f = g + λ·h (paper: 1.4).
        neighbours: successors sampled from P(s'|s) per expansion (paper: 50).
        goal_radius: a successor this close to the goal (Euclidean, latent units) reaches it
            (paper: 1.5).
        prune_threshold: transitions whose generated pair the classifier scores below this are
            pruned (no pruning without a classifier).
        prune: ``lazy`` (check a transition when its node is popped) or ``eager`` (check all
            successors of an expansion in one batch); the same path either way.
        truncate: Gaussian samples are truncated at this many standard deviations.
        max_nodes: expansion budget.
        max_seconds: wall-time budget.
    """

    relaxation: float = bounded(1.4, ge=0.0)
    neighbours: int = bounded(50, ge=1)
    goal_radius: float = bounded(1.5, gt=0.0)
    prune_threshold: float = bounded(0.5, ge=0.0, le=1.0)
    prune: Prune = Prune.LAZY
    truncate: float = bounded(3.0, gt=0.0)
    max_nodes: int = bounded(500, ge=1)
    max_seconds: float = bounded(5.0, gt=0.0)


@dataclass(frozen=True)
class GraphConfig(Config):
    """Settings of the graph planner.

    Attributes:
        neighbours: nearest nodes each node is linked to (the links are made symmetric).
        connect: nearest nodes the start and the goal encodings are linked to.
        relaxation: λ in f = g + λ·h (1: shortest paths; larger: greedier).
        max_frames: nodes at most (a seeded subset of the frames; 0: every frame).
        dataset: the dataset whose frames are the nodes ('': the CIGAN's training dataset,
            from its run's provenance).
        seed: draws the subset when ``max_frames`` is set.
        frame_check: a nearest-neighbour link whose two frames differ in more pixels than
            this quantile of the recorded transitions' frames do costs
            ``vpa.plan.graph.FLAGGED_LINK_FACTOR`` times its length, so that a path takes it
            only where nothing else joins the two parts (0: every link costs its length;
            recorded transitions are never flagged). See
            :func:`vpa.plan.graph.changed_pixels` for why and what it measured.
        redraw_retries: the planner's redraw check (0: off). After each search the path is
            decoded and each waypoint image compared with the recorded frame it stands for
            (:func:`vpa.plan.score.redraw_checks`: as many objects of each colour, their
            area within 30%), and with the real start (objects keep their size along a
            plan: rigid blocks, the rope unless it folds); a node G does not draw so is
            avoided (entering it costs ``vpa.plan.graph.FLAGGED_LINK_FACTOR`` times) and the
            search runs again, at most this many times, like a lazy collision check. The
            plan with the fewest bad waypoints is kept. Search only: the graph itself (its
            cache key) does not change. Unset: the domain's
            (:attr:`vpa.domains.DomainProfile.graph`: 20 for the rope, else 0).
    """

    neighbours: int = bounded(10, ge=1)
    connect: int = bounded(10, ge=1)
    relaxation: float = bounded(1.0, ge=0.0)
    max_frames: int = bounded(0, ge=0)
    dataset: str = ""
    seed: int = bounded(0, ge=0)
    frame_check: float = bounded(0.9, ge=0.0, le=1.0)
    redraw_retries: int | None = bounded(None, ge=0)

    def key(self) -> tuple[int | str | float, ...]:
        """What decides the graph itself (``connect``, ``relaxation`` and ``redraw_retries``
        only the search)."""
        base: tuple[int | str | float, ...] = (self.neighbours, self.max_frames, self.dataset,
                                               self.seed)
        # a graph cached before frame_check existed keeps its key
        return (*base, self.frame_check) if self.frame_check else base


class PlannerKind(enum.StrEnum):
    """How a latent path is found (``graph`` and ``graph-frames`` are ours, not the paper's:
    :mod:`vpa.plan.graph`)."""

    INTERPOLATE = "interpolate"
    ASTAR = "astar"
    GRAPH = "graph"
    GRAPH_FRAMES = "graph-frames"


PLANNERS = tuple(m.value for m in PlannerKind)
"""``graph`` and ``graph-frames`` are ours, not the paper's (:mod:`vpa.plan.graph`)."""
GRAPH_PLANNERS = (PlannerKind.GRAPH.value, PlannerKind.GRAPH_FRAMES.value)
"""The planners that search the graph of recorded frames (and need it)."""


def check_select(rule: str) -> str | None:
    """The problem with a selection rule, or None."""
    if rule in ("auto", "first") or (rule.startswith("index:") and rule[6:].isdigit()):
        return None
    return f"select {rule!r} is not 'auto', 'first' or 'index:K' (K a plan index >= 0)"


@dataclass(frozen=True)
class PlanConfig(Config):
    """Everything that decides a plan.

    Attributes:
        planner: ``interpolate`` (linear in latent space), ``astar``, ``graph`` (A* over
            the encodings of the recorded frames, decoded by G; :mod:`vpa.plan.graph`) or
            ``graph-frames`` (the same path, but its images are the recorded frames at its
            nodes: retrieved, not imagined; one candidate; not for a C3IGAN, whose recorded
            frames show other obstacles).
        waypoints: K, transitions of an interpolated plan, and at most K of a graph plan
            (its nodes picked evenly along the path's length; A* finds its own length).
        samples: candidate plans (noise samples z) to decode and score.
        select: which candidate to return: ``auto`` (best autoselect score), ``first`` or
            ``index:K`` (candidate K; the evaluator's "hand-selected" is the best K by true
            outcome).
        seed: seeds the encoding restarts, the noise samples and the A* successors.
        alpha: α of the autoselect score (paper: 3).
        beta: β of the autoselect score (paper: 1).
        min_object_px: components smaller than this are not objects (object check).
        batch_size: rows per generator call when decoding (0: every pair in one call; 1: the
            unbatched reference).
        encode: how start and goal are encoded.
        astar: the A* settings.
        graph: the graph planner's settings.
    """

    planner: PlannerKind = PlannerKind.INTERPOLATE
    waypoints: int = bounded(16, ge=1)
    samples: int = bounded(8, ge=1)
    select: str = "auto"
    seed: int = bounded(0, ge=0)
    alpha: float = bounded(ALPHA, ge=0.0)
    beta: float = bounded(BETA, ge=0.0)
    min_object_px: int = bounded(MIN_AREA_PX, ge=1)
    batch_size: int = bounded(0, ge=0)
    encode: EncodeConfig = field(default_factory=EncodeConfig)
    astar: AStarConfig = field(default_factory=AStarConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)

    def problems(self) -> list[str]:
        """The selection rule's problem, if any."""
        sel = check_select(self.select)
        return [sel] if sel else []

    def for_domain(self, domain: str) -> PlanConfig:
        """This config with the settings left unset taken from ``domain``'s profile
        (:func:`vpa.domains.graph_defaults`)."""
        unset = {k: v for k, v in domains.graph_defaults(domain).items()
                 if getattr(self.graph, k) is None}
        return self.replace(graph=self.graph.replace(**unset)) if unset else self
