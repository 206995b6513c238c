"""A* in latent space (paper, IV-B and appendix "A* Search Details").

Nodes are latent states. Expanding a node s samples ``neighbours`` (50) successors from the
learned transition P(s'|s) = N(s + δ(s), σ(s)), in one batch through the transition network;
a transition s → s' is pruned when the transition classifier scores the generated pair
G(z, s, s') below ``prune_threshold``. Cost and heuristic are Euclidean; nodes are taken in
order of g + λ·h with the relaxation λ = 1.4 (greedier than A*, as in the paper). A successor
within ``goal_radius`` (1.5) of the goal ends the search (tested when it is generated, on
successors whose transition passes the classifier): the path is start … s_m, goal.

Pruning, two equivalent schedules (``prune``):

- ``eager``: every expansion sends its 50 successor pairs through G and the classifier in one
  batch and pushes only those that pass.
- ``lazy`` (default): successors are pushed unchecked; a node's incoming transition is checked
  when the node is popped for expansion (and a goal-reaching successor's when it is
  generated). Pruned nodes are then never expanded, never reach the goal and never lie on a
  returned path, and the valid nodes are expanded in the same order with the same samples, so
  the search returns the same path as ``eager`` (tested) while G and the classifier see one
  pair per expansion instead of 50: most generated successors are never popped.

Sampling radius: every Gaussian sample is truncated at ``truncate`` (3) standard deviations
per dimension, so each hop obeys |s' − s − δ(s)|_i ≤ truncate·σ_i(s), hence
‖s' − s‖ ≤ ‖δ(s)‖ + truncate·‖σ(s)‖ ≤ √S·(max_delta + truncate·max_std). The last hop, to the
goal itself, is at most ``goal_radius`` long.

Budgets: ``max_nodes`` expansions and ``max_seconds`` of wall time; running out of either (or
of open nodes, when everything is pruned) raises :class:`PlanError` saying how close the search
got.

Shape legend: S latent size, Z noise size, M neighbours per expansion.
"""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from vpa.errors import PlanError
from vpa.models.cigan import CIGAN
from vpa.models.classifier import TransitionClassifier
from vpa.plan.config import AStarConfig
from vpa.plan.config import Prune as Prune  # re-exported
from vpa.plan.decode import generate_pairs


@dataclass
class SearchResult:
    """What one A* search found.

    Attributes:
        latents: (M+1, S) float32 path: the start, the expanded states, then the goal.
        expansions: nodes expanded.
        generated: successors sampled.
        checked: transitions the classifier scored.
        pruned: transitions it pruned.
        seconds: wall time.
    """

    latents: np.ndarray
    expansions: int
    generated: int
    checked: int
    pruned: int
    seconds: float

    def stats(self) -> dict[str, float | int]:
        """JSON-able counters."""
        return {"expansions": self.expansions, "generated": self.generated,
                "checked": self.checked, "pruned": self.pruned, "seconds": self.seconds,
                "hops": len(self.latents) - 1}


def sample_successors(model: CIGAN, s: Tensor, n: int, truncate: float,
                      generator: torch.Generator | None) -> Tensor:
    """n truncated samples of P(s'|s) for one state: (S,) → (n, S)."""
    with torch.no_grad():
        delta, std = model.transition(s[None])  # 2 x (1, S)
        eps = torch.randn(n, s.shape[0], generator=generator, device=s.device)  # (n, S)
        return s[None] + delta + std * eps.clamp(-truncate, truncate)  # (n, S)


class _Edges:
    """Scores transitions s → s' with the classifier on G(z, s, s'), batched."""

    def __init__(self, model: CIGAN, classifier: TransitionClassifier | None, z: Tensor,
                 context: Tensor | None, threshold: float) -> None:
        self.model, self.classifier, self.z = model, classifier, z
        self.context, self.threshold = context, threshold
        self.checked = 0
        self.pruned = 0

    def ok(self, s: np.ndarray, s2: np.ndarray) -> np.ndarray:
        """Which transitions pass: (M, S), (M, S) → (M,) bool (all, without a classifier)."""
        if self.classifier is None or len(s) == 0:
            return np.ones(len(s), dtype=bool)
        device = self.z.device
        a = torch.as_tensor(s, dtype=torch.float32, device=device)
        b = torch.as_tensor(s2, dtype=torch.float32, device=device)
        with torch.no_grad():
            o, o2 = generate_pairs(self.model, a, b, self.z[None].expand(len(a), -1),
                                   self.context)  # 2 x (M, C, 64, 64)
            keep = (self.classifier.prob(o, o2) >= self.threshold).cpu().numpy()  # (M,)
        self.checked += len(keep)
        self.pruned += int((~keep).sum())
        return keep


def search(model: CIGAN, start: Tensor, goal: Tensor, config: AStarConfig, *,
           classifier: TransitionClassifier | None = None, context: Tensor | None = None,
           noise: Tensor | None = None, generator: torch.Generator | None = None
           ) -> SearchResult:
    """Find a latent path from ``start`` to within ``goal_radius`` of ``goal``.

    Args:
        model: the CIGAN (its transition network samples successors, G draws pairs).
        start: (S,) start latent.
        goal: (S,) goal latent.
        config: the search settings.
        classifier: prunes implausible generated transitions; None: no pruning.
        context: (1, C, 64, 64) obstacles image (C3IGAN), for the pairs the classifier sees.
        noise: (Z,) noise z for the pairs the classifier sees (zeros when None).
        generator: random source of the successor samples.

    Returns:
        The path (start … goal) and the search's counters.

    Raises:
        PlanError: "no plan found ..." when a budget runs out or every successor is pruned.
    """
    problems = config.problems()
    if problems:
        raise PlanError("; ".join(problems))
    t0 = time.perf_counter()
    device = start.device
    z = torch.zeros(model.config.z_dim, device=device) if noise is None else noise.to(device)
    edges = _Edges(model, classifier, z, context, config.prune_threshold)
    lazy = config.prune is Prune.LAZY
    goal_np = goal.detach().cpu().numpy().astype(np.float64)
    start_np = start.detach().cpu().numpy().astype(np.float64)
    states = [start_np]
    parents = [-1]
    costs = [0.0]
    h0 = float(np.linalg.norm(start_np - goal_np))
    best_h = h0
    if h0 <= config.goal_radius:
        return SearchResult(np.stack([start_np, goal_np]).astype(np.float32), 0, 0, 0, 0,
                            time.perf_counter() - t0)
    counter = 0  # heap tie-break: first pushed, first popped
    heap: list[tuple[float, int, int]] = [(config.relaxation * h0, counter, 0)]
    expansions = generated = 0
    m = config.neighbours

    def result(path: list[np.ndarray]) -> SearchResult:
        return SearchResult(np.stack(path).astype(np.float32), expansions, generated,
                            edges.checked, edges.pruned, time.perf_counter() - t0)

    while heap:
        if expansions >= config.max_nodes or time.perf_counter() - t0 >= config.max_seconds:
            break
        _, _, node = heapq.heappop(heap)
        if lazy and node > 0 and not edges.ok(states[parents[node]][None], states[node][None])[0]:
            continue  # its transition is pruned: never expanded
        expansions += 1
        s = torch.as_tensor(states[node], dtype=torch.float32, device=device)
        succ = sample_successors(model, s, m, config.truncate, generator)  # (M, S)
        generated += m
        succ_np = succ.cpu().numpy().astype(np.float64)  # (M, S)
        if not lazy:
            succ_np = succ_np[edges.ok(np.repeat(states[node][None], m, 0), succ_np)]
        if len(succ_np) == 0:
            continue
        hop = np.linalg.norm(succ_np - states[node], axis=1)  # (M',)
        h = np.linalg.norm(succ_np - goal_np, axis=1)  # (M',)
        g = costs[node] + hop
        reached = np.flatnonzero(h <= config.goal_radius)
        if len(reached) and lazy:  # the goal is only reached through a valid transition
            passed = edges.ok(np.repeat(states[node][None], len(reached), 0), succ_np[reached])
            reached = reached[passed]
        best_h = min(best_h, float(h.min()))
        if len(reached):
            i = int(reached[np.argmin(g[reached] + h[reached])])  # the cheapest way in
            chain = []
            while node >= 0:
                chain.append(states[node])
                node = parents[node]
            return result([*chain[::-1], succ_np[i], goal_np])  # start ... s_m, goal
        for j in range(len(succ_np)):
            states.append(succ_np[j])
            parents.append(node)
            costs.append(float(g[j]))
            counter += 1
            heapq.heappush(heap, (float(g[j] + config.relaxation * h[j]), counter,
                                  len(states) - 1))
    seconds = time.perf_counter() - t0
    out_of_nodes = not heap and expansions < config.max_nodes and seconds < config.max_seconds
    why = "every sampled transition was pruned" if out_of_nodes else "the budget ran out"
    raise PlanError(
        f"no plan found: {why} after {expansions} expansions in {seconds:.2f} s (budget "
        f"{config.max_nodes} nodes, {config.max_seconds:g} s); the closest node is {best_h:.2f} "
        f"from the goal (start {h0:.2f}, goal radius {config.goal_radius:g}); {edges.pruned} of "
        f"{edges.checked} transitions checked were pruned (threshold "
        f"{config.prune_threshold:g}). Raise max_nodes/max_seconds, lower prune_threshold, or "
        "plan with --planner interpolate")
