"""Replay in Rerun: any episode, any dataset, executions beside their plans.

    from vpa.replay import ReplayConfig, replay
    result = replay(ReplayConfig(paths=("datasets/rope",), save=Path("rope.rrd")))

or ``vpa replay PATH... --save out.rrd [--spawn] [--episodes ID,...] [--json]``.

One recording; every episode is a subtree ``/episodes/<stream>/<id>/`` with these parts
(:mod:`vpa.replay.layout` names them)::

    observation/image        EncodedImage   the observed frames (PNG bytes as stored)
    observation/action       Arrows2D       the action at that frame, in image pixels
    context/image            EncodedImage   obstacles alone
    state/<name>             Scalars        one series per state column (facts.state_names)
    action/<name>            Scalars        one series per action column (facts.action_names)
    events                   TextLog        /event messages (not the per-step 'distance' ones)
    info                     TextDocument   static: facts, status, topics, warnings
  executions add:
    goal/image               EncodedImage   the goal
    plan/image               EncodedImage   the waypoint tracked at that step (the goal once a
                                            plan is passed); a plan under review: waypoint i
                                            at step i
    plan/track/{plan,waypoint} Scalars      which plan and waypoint is tracked: drops = replans
    plan/strip               EncodedImage   every waypoint of the plan in force, in rows
    plan/strip/tracked       Boxes2D        the tracked waypoint, boxed on the strip
    plan/scores              TextDocument   per planning step: every candidate's scores, the
                                            chosen one marked
    tracker/image            EncodedImage   what the tracker was given (reconstruct_observation)
    distance                 Scalars        distance to goal
    status                   TextDocument   per step: what is tracked, the distance; then the
                                            outcome
    outcome                  TextLog        at the last step: success or not, final distance
    outcome/final_distance   Scalars        the final distance, at the last step

The layout (:mod:`vpa.replay.blueprint`, pictures in ``docs/replay.md``): a tab per task with
its methods side by side and each execution one click away; a plan file's own tab; a dataset's
overview and a tab per episode. The summaries of the replayed episodes are stored in the
recording (:mod:`vpa.replay.index`).

Timelines: ``step`` (the episode's own step; everything aligns on it, so several executions
compare step by step) and ``log_time`` (wall clock from the MCAP log times). Sent with
``send_columns``: images are never decoded on the way.

Execution episodes: the convention the act loop writes (and replay reads)
--------------------------------------------------------------------------
- ``/event`` kind ``replan``, detail ``{"plan": <id>}``, at the step each adopted plan is made,
  the first plan included; ids are integers, unique and increasing within the episode.
- At that step ``t``: the plan's waypoint images on ``/plan/image`` in waypoint order, each
  with a ``/plan/latent`` ``(step=t, plan=<id>, index=i)`` in the same order. Waypoint ``i`` is
  the imagined observation of step ``t + i`` (waypoint 0: the current observation as the model
  sees it); the ``replan`` detail may carry ``steps_per_waypoint`` (1 when absent), from which
  replay shows at each step the waypoint being tracked, until the next plan takes over.
- ``/plan/score`` ``(step=t, plan=<id>, name, value)`` for every plan considered at ``t``.
- ``/event`` kind ``distance``, detail ``{"distance": <float>}``, every step: the distance
  to the goal the loop measures (the task's success metric when it is known).
- ``/event`` kind ``done``, detail ``{"success", "final_distance", "steps", "reason"}``, at
  the last step: the outcome (without it the execution shows as unfinished).
- ``/goal/image`` once (step 0), or again whenever the goal changes.
Details and tolerated variants: :mod:`vpa.replay.execution`. How actions are drawn (the
world → pixel map from ``env_params``): :mod:`vpa.replay.geometry`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vpa.replay.episodes import EpisodeSummary, log_episode
    from vpa.replay.recording import ReplayConfig, ReplayResult, replay

__all__ = ["EpisodeSummary", "ReplayConfig", "ReplayResult", "log_episode", "replay"]

_LAZY = {"EpisodeSummary": "episodes", "log_episode": "episodes", "ReplayConfig": "recording",
         "ReplayResult": "recording", "replay": "recording"}


def __getattr__(name: str) -> Any:
    # Lazy (PEP 562): importing vpa.replay.layout, as the `vpa` command does on every start,
    # must not import rerun (~0.5 s); the first use of the API does.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"vpa.replay.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
