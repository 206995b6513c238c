"""The layout a replay opens with, so that nothing needs arranging by hand.

- one tab per episode: observation (with the action arrows) and context on the left; state
  and action plots, the event log and the facts on the right;
- one tab per execution: executed frame | imagined plan frame | goal in a row, then distance to
  goal with the plan being tracked, plan scores, state, events and facts;
- with two or more executions, a first ``compare executions`` tab: one row of executed | plan
  | goal per execution and shared plots (distance, plan score) and log over all of them, on
  the same ``step`` timeline.

The time panel starts on the ``step`` timeline. Past ``max_tabs`` episodes the rest are in the
recording (and its entity tree) but get no tab of their own, which keeps the viewer quick.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

from vpa.replay import layout as L
from vpa.replay.episodes import EpisodeSummary
from vpa.replay.layout import DEFAULT_MAX_TABS


def tab_name(ep: EpisodeSummary) -> str:
    """``<stream> · <id>``: the stream is visible at a glance."""
    return f"{ep.stream} · {ep.episode_id}"


def _image(ep: EpisodeSummary, part: str, name: str) -> rrb.Spatial2DView:
    # The observation view's origin is observation/ so that the action arrows are in it; the
    # plan view is the image alone (plan/ also holds the tracking and score series).
    origin = f"{ep.root}/{part}" if part == L.PLAN_IMAGE else f"{ep.root}/{part.split('/')[0]}"
    return rrb.Spatial2DView(origin=origin, name=name)


def _notes(ep: EpisodeSummary) -> rrb.Tabs:
    views: list[rrb.View] = []
    if ep.has(L.EVENTS):
        views.append(rrb.TextLogView(origin=f"{ep.root}/{L.EVENTS}", name="events"))
    views.append(rrb.TextDocumentView(origin=f"{ep.root}/{L.INFO}", name="facts"))
    return rrb.Tabs(*views)


def episode_tab(ep: EpisodeSummary) -> rrb.Container:
    """The tab of a labelled or observation episode."""
    left: list[rrb.View] = [_image(ep, L.OBS_IMAGE, "observation")]
    if ep.has(L.CONTEXT_IMAGE):
        left.append(_image(ep, L.CONTEXT_IMAGE, "context"))
    right: list[rrb.View | rrb.Container] = []
    if ep.has(L.STATE):
        right.append(rrb.TimeSeriesView(origin=f"{ep.root}/{L.STATE}", name="state"))
    if ep.has(L.ACTION):
        right.append(rrb.TimeSeriesView(origin=f"{ep.root}/{L.ACTION}", name="action"))
    right.append(_notes(ep))
    return rrb.Horizontal(rrb.Vertical(*left), rrb.Vertical(*right), column_shares=[2, 3],
                          name=tab_name(ep))


def _execution_row(ep: EpisodeSummary, titled: bool) -> rrb.Horizontal:
    prefix = f"{ep.episode_id}: " if titled else ""
    views: list[rrb.View] = [_image(ep, L.OBS_IMAGE, f"{prefix}executed")]
    if ep.has(L.TRACKER_IMAGE):
        views.append(_image(ep, L.TRACKER_IMAGE, f"{prefix}as the tracker saw it"))
    if ep.has(L.PLAN_IMAGE):
        views.append(_image(ep, L.PLAN_IMAGE, f"{prefix}imagined plan"))
    if ep.has(L.GOAL_IMAGE):
        views.append(_image(ep, L.GOAL_IMAGE, f"{prefix}goal"))
    return rrb.Horizontal(*views, name=ep.episode_id)


def execution_tab(ep: EpisodeSummary) -> rrb.Container:
    """The tab of one execution: executed | plan | goal, then its plots."""
    plots: list[rrb.View | rrb.Container] = []
    track = [f"+ {ep.root}/{L.DISTANCE}", f"+ {ep.root}/{L.PLAN_TRACK}/**"]
    if ep.has(L.DISTANCE) or ep.has(L.PLAN_TRACK):
        plots.append(rrb.TimeSeriesView(origin=ep.root, contents=track,
                                        name="distance to goal · plan tracked"))
    if ep.has(L.PLAN_SCORE) or ep.has(L.PLAN_CANDIDATES):
        plots.append(rrb.TimeSeriesView(
            origin=ep.root, contents=[f"+ {ep.root}/{L.PLAN_SCORE}/**",
                                      f"+ {ep.root}/{L.PLAN_CANDIDATES}/**"],
            name="plan score"))
    if ep.has(L.STATE):
        plots.append(rrb.TimeSeriesView(origin=f"{ep.root}/{L.STATE}", name="state"))
    plots.append(_notes(ep))
    return rrb.Vertical(_execution_row(ep, titled=False), rrb.Horizontal(*plots),
                        row_shares=[3, 2], name=tab_name(ep))


def compare_tab(executions: Sequence[EpisodeSummary]) -> rrb.Container:
    """Several executions on the same ``step`` timeline: rows of frames, shared plots."""
    rows = [_execution_row(ep, titled=True) for ep in executions]
    origin = f"{L.ROOT}/{executions[0].stream}"
    shared: list[rrb.View] = [
        rrb.TimeSeriesView(origin=origin, contents=[f"+ {ep.root}/{L.DISTANCE}"
                                                    for ep in executions],
                           name="distance to goal"),
        rrb.TimeSeriesView(origin=origin, contents=[f"+ {ep.root}/{L.PLAN_SCORE}/**"
                                                    for ep in executions],
                           name="plan score"),
        rrb.TextLogView(origin=origin, contents=[f"+ {ep.root}/{L.EVENTS}" for ep in executions],
                        name="events"),
    ]
    return rrb.Vertical(rrb.Vertical(*rows), rrb.Horizontal(*shared),
                        row_shares=[max(len(rows), 1) * 2, 2], name="compare executions")


def make_blueprint(episodes: Sequence[EpisodeSummary],
                   max_tabs: int = DEFAULT_MAX_TABS) -> rrb.Blueprint:
    """The blueprint of a replay of ``episodes`` (in replay order).

    Args:
        episodes: what was sent.
        max_tabs: at most this many episode tabs (and compared executions).
    """
    executions = [ep for ep in episodes if ep.is_execution]
    others = [ep for ep in episodes if not ep.is_execution]
    tabs: list[rrb.Container] = []
    if len(executions) > 1:
        tabs.append(compare_tab(executions[:max_tabs]))
    tabs += [execution_tab(ep) for ep in executions[:max_tabs]]
    tabs += [episode_tab(ep) for ep in others[: max(0, max_tabs - len(executions))]]
    return rrb.Blueprint(
        rrb.Tabs(*tabs, name="vpa replay"),
        rrb.TimePanel(timeline=L.TIMELINE_STEP),
        rrb.SelectionPanel(state="collapsed"),
        auto_views=False,
    )


def tab_count(n_episodes: int, n_executions: int, max_tabs: int = DEFAULT_MAX_TABS) -> int:
    """How many episodes get a tab (the rest are only in the entity tree)."""
    return min(n_executions, max_tabs) + min(n_episodes - n_executions,
                                             max(0, max_tabs - n_executions))
