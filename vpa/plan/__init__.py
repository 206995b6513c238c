"""Visual planning: encode image → latent, plan in latent space, decode, score, select.

    from vpa.plan import Planner, PlanConfig
    result = Planner(cigan, PlanConfig(planner="astar"), classifier=clf,
                     domain="rope-static").plan(start, goal, context=ctx)

Modules: :mod:`~vpa.plan.encode` (optimisation through G), :mod:`~vpa.plan.interpolate`,
:mod:`~vpa.plan.astar` (latent A*), :mod:`~vpa.plan.decode` (latent path → images),
:mod:`~vpa.plan.score` (autoselection), :mod:`~vpa.plan.planner` (all of it),
:mod:`~vpa.plan.plan_log` (a plan as a log), :mod:`~vpa.plan.start_goal` (start and goal images).
"""

from vpa.plan.astar import AStarConfig
from vpa.plan.encode import EncodeConfig, Encoding
from vpa.plan.planner import Candidate, PlanConfig, Planner, PlanResult

__all__ = ["AStarConfig", "Candidate", "EncodeConfig", "Encoding", "PlanConfig", "PlanResult",
           "Planner"]
