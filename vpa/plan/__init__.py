"""Visual planning: encode image → latent, plan in latent space, decode, score, select.

    from vpa.plan import Planner, PlanConfig
    result = Planner(cigan, PlanConfig(planner="astar"), classifier=clf,
                     domain="rope-static").plan(start, goal, context=ctx)

Modules: :mod:`~vpa.plan.config` (the settings), :mod:`~vpa.plan.encode` (optimisation
through G), :mod:`~vpa.plan.interpolate`, :mod:`~vpa.plan.astar` (latent A*),
:mod:`~vpa.plan.decode` (latent path → images), :mod:`~vpa.plan.score` (autoselection),
:mod:`~vpa.plan.planner` (all of it), :mod:`~vpa.plan.plan_log` (a plan as a log),
:mod:`~vpa.plan.start_goal` (start and goal images).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from vpa.plan.config import AStarConfig, EncodeConfig, PlanConfig

if TYPE_CHECKING:
    from vpa.plan.encode import Encoding
    from vpa.plan.planner import Candidate, Planner, PlanResult

__all__ = ["AStarConfig", "Candidate", "EncodeConfig", "Encoding", "PlanConfig", "PlanResult",
           "Planner"]

_LAZY = {"Encoding": "encode", "Candidate": "planner", "Planner": "planner",
         "PlanResult": "planner"}


def __getattr__(name: str) -> Any:
    # Lazy (PEP 562): the command line reads the settings for its flags; torch loads when a
    # plan is made.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"vpa.plan.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
