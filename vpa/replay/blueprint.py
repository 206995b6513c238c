"""The layout a replay opens with: readable at a glance, nothing to arrange by hand.

Executions (``vpa eval``, ``vpa demo``, ``vpa act``) are grouped by task, one top-level tab per
task (``task 000``), so stepping through tasks is one click each and the first task is where
the viewer opens. Inside a task's tab:

- ``all methods`` (opened first): the goal once, then one column per method: the executed
  frame, the waypoint it is tracking at that step, and a status line (step, waypoint, distance;
  the outcome from the last step on). Below: distance to goal and tracked waypoint of every
  method on the same ``step`` axis (one colour per method, the same in every task; a dot marks
  each end), and the outcome log.
- one tab per method (one click away): executed | as the tracker saw it | tracked waypoint |
  goal, the plan's waypoints in a strip with the tracked one boxed, then the plots and a tab
  group with the plan-score table, events, facts and state.

A plan under review (``vpa replay plan.mcap``: no actions) gets a tab of its own: start |
waypoint (step *i* shows waypoint *i*) | goal, the strip of all waypoints, the score table.

A dataset (``vpa replay DIR``): an ``overview`` tab with the observations of the first
episodes side by side on the shared ``step`` timeline, then one tab per episode: observation
(with the action arrows) and context, state and action plots, events and facts. Tab titles
drop the prefix the dataset's episode ids share.

The side panels start collapsed and the time panel starts on the ``step`` timeline. Past
``max_tabs`` tasks (or episodes) the rest are in the recording and its entity tree but get no
tab, which keeps the viewer quick.
"""

from __future__ import annotations

import posixpath
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import rerun as rr
import rerun.blueprint as rrb

from vpa.replay import layout as L
from vpa.replay.episodes import EpisodeSummary
from vpa.replay.layout import DEFAULT_MAX_TABS, OVERVIEW_MAX

COMPARE_TAB = "all methods"


@dataclass(frozen=True)
class Focus:
    """Which tab the layout opens on (default: the first task's ``all methods``).

    Attributes:
        task: a task id: that task's ``all methods`` view.
        episode: an episode's entity root: that episode's own tab.
    """

    task: str = ""
    episode: str = ""


def short_ids(ids: Sequence[str]) -> dict[str, str]:
    """Episode ids without the prefix (up to a ``-``/``_``) they all share."""
    if len(ids) < 2:
        return {i: i for i in ids}
    common = ids[0]
    for i in ids[1:]:
        while not i.startswith(common):
            common = common[:-1]
    cut = max(common.rfind("-"), common.rfind("_")) + 1
    short = {i: i[cut:] or i for i in ids}
    return short if len(set(short.values())) == len(short) else {i: i for i in ids}


def _view(ep: EpisodeSummary, part: str, name: str, labels: bool = True) -> rrb.Spatial2DView:
    # The observation view's origin is observation/ so that the action arrows are in it; the
    # plan and strip views hold their image alone (the strip's tracked box is below it).
    if part == L.OBS_IMAGE:
        arrows = f"{ep.root}/{L.OBS_ACTION}"
        hide: dict[Any, Any] = {arrows: rr.Arrows2D.from_fields(show_labels=False).visualizer()}
        return rrb.Spatial2DView(origin=f"{ep.root}/observation", name=name,
                                 overrides=None if labels or not ep.has(L.OBS_ACTION) else hide)
    if part == L.PLAN_STRIP:
        return rrb.Spatial2DView(origin=f"{ep.root}/{part}", name=name)
    return rrb.Spatial2DView(origin=f"{ep.root}/{part}", contents="$origin", name=name)


def _plot(name: str, entities: Sequence[str],
          corner: Literal["LeftTop", "RightTop"] = "LeftTop") -> rrb.TimeSeriesView:
    # Legend corners where the lines are not: distances fall, waypoint indices rise.
    origin = posixpath.commonpath(list(entities)) if entities else "/"
    return rrb.TimeSeriesView(origin=origin, contents=[f"+ {e}" for e in entities], name=name,
                              plot_legend=rrb.PlotLegend(corner=corner))


def _notes(ep: EpisodeSummary, first: Sequence[rrb.View] = ()) -> rrb.Tabs:
    views: list[rrb.View] = list(first)
    if ep.has(L.EVENTS):
        views.append(rrb.TextLogView(origin=f"{ep.root}/{L.EVENTS}", name="events"))
    views.append(rrb.TextDocumentView(origin=f"{ep.root}/{L.INFO}", name="facts"))
    if ep.has(L.STATE):
        views.append(rrb.TimeSeriesView(origin=f"{ep.root}/{L.STATE}", name="state"))
    if ep.has(L.ACTION):
        views.append(rrb.TimeSeriesView(origin=f"{ep.root}/{L.ACTION}", name="action"))
    return rrb.Tabs(*views, name="notes")


def episode_tab(ep: EpisodeSummary, name: str) -> rrb.Container:
    """The tab of a labelled or observation episode."""
    left: list[rrb.View] = [_view(ep, L.OBS_IMAGE, f"{name} · observation")]
    if ep.has(L.CONTEXT_IMAGE):
        left.append(_view(ep, L.CONTEXT_IMAGE, "context"))
    right: list[rrb.View | rrb.Container] = []
    if ep.has(L.ACTION):
        right.append(rrb.TimeSeriesView(origin=f"{ep.root}/{L.ACTION}", name="action"))
    if ep.has(L.STATE):
        right.append(rrb.TimeSeriesView(origin=f"{ep.root}/{L.STATE}", name="state"))
    notes: list[rrb.View] = []
    if ep.has(L.EVENTS):
        notes.append(rrb.TextLogView(origin=f"{ep.root}/{L.EVENTS}", name="events"))
    notes.append(rrb.TextDocumentView(origin=f"{ep.root}/{L.INFO}", name="facts"))
    right.append(rrb.Tabs(*notes))
    return rrb.Horizontal(rrb.Vertical(*left, row_shares=[3, 2][: len(left)]),
                          rrb.Vertical(*right), column_shares=[3, 2], name=name)


def overview_tab(episodes: Sequence[EpisodeSummary], names: dict[str, str]) -> rrb.Container:
    """The observations of up to :data:`OVERVIEW_MAX` episodes side by side."""
    shown = list(episodes[:OVERVIEW_MAX])
    columns = 4 if len(shown) > 6 else 3 if len(shown) > 4 else min(len(shown), 2)
    views = [_view(ep, L.OBS_IMAGE, names[ep.episode_id], labels=False) for ep in shown]
    return rrb.Grid(*views, grid_columns=columns, name="overview")


def _status(ep: EpisodeSummary, name: str = "status") -> rrb.TextDocumentView:
    return rrb.TextDocumentView(origin=f"{ep.root}/{L.STATUS}", name=name)


def execution_tab(ep: EpisodeSummary, name: str) -> rrb.Container:
    """One execution: executed | tracker | tracked waypoint | goal, the strip, the plots."""
    frames: list[rrb.View] = [_view(ep, L.OBS_IMAGE, "executed")]
    if ep.has(L.TRACKER_IMAGE):
        frames.append(_view(ep, L.TRACKER_IMAGE, "as the tracker saw it"))
    if ep.has(L.PLAN_IMAGE):
        frames.append(_view(ep, L.PLAN_IMAGE, "tracked waypoint"))
    if ep.has(L.GOAL_IMAGE):
        frames.append(_view(ep, L.GOAL_IMAGE, "goal"))
    rows: list[rrb.View | rrb.Container] = [rrb.Horizontal(*frames)]
    shares = [5.0]
    if ep.has(L.PLAN_STRIP):
        rows.append(rrb.Horizontal(_view(ep, L.PLAN_STRIP, "plan (tracked waypoint boxed)"),
                                   _status(ep),
                                   column_shares=[3, 1]))
        shares.append(2.0)
    else:
        rows.append(_status(ep))
        shares.append(0.6)
    plots: list[rrb.View | rrb.Container] = []
    if ep.has(L.DISTANCE):
        plots.append(_plot("distance to goal", [f"{ep.root}/{L.DISTANCE}",
                                                f"{ep.root}/{L.FINAL_DISTANCE}"], "RightTop"))
    if ep.has(L.PLAN_WAYPOINT):
        plots.append(_plot("tracked waypoint (index)", [f"{ep.root}/{L.PLAN_WAYPOINT}"]))
    scores = ([rrb.TextDocumentView(origin=f"{ep.root}/{L.PLAN_SCORES}", name="plan scores")]
              if ep.has(L.PLAN_SCORES) else [])
    plots.append(_notes(ep, scores))
    rows.append(rrb.Horizontal(*plots))
    shares.append(3.0)
    return rrb.Vertical(*rows, row_shares=shares, name=name)


def plan_tab(ep: EpisodeSummary, name: str) -> rrb.Container:
    """A plan under review: start | waypoint | goal, every waypoint in a strip, its scores."""
    frames = [_view(ep, L.OBS_IMAGE, "start"), _view(ep, L.PLAN_IMAGE, "waypoint (step = index)")]
    if ep.has(L.GOAL_IMAGE):
        frames.append(_view(ep, L.GOAL_IMAGE, "goal"))
    rows: list[rrb.View | rrb.Container] = [rrb.Horizontal(*frames)]
    if ep.has(L.PLAN_STRIP):
        rows.append(_view(ep, L.PLAN_STRIP, "plan: every waypoint"))
    below: list[rrb.View | rrb.Container] = [_status(ep)]
    if ep.has(L.PLAN_SCORES):
        below.insert(0, rrb.TextDocumentView(origin=f"{ep.root}/{L.PLAN_SCORES}",
                                             name="plan scores"))
    rows.append(rrb.Horizontal(*below, _notes(ep), column_shares=[2, 1, 1][: len(below) + 1]))
    return rrb.Vertical(*rows, row_shares=[4, 2, 2][: len(rows)], name=name)


def compare_tab(executions: Sequence[EpisodeSummary]) -> rrb.Container:
    """A task's executions side by side: goal once, a column per method, shared plots."""
    first = executions[0]
    left: list[rrb.View] = []
    if first.has(L.GOAL_IMAGE):
        left.append(_view(first, L.GOAL_IMAGE, "goal"))
    if first.has(L.CONTEXT_IMAGE):
        left.append(_view(first, L.CONTEXT_IMAGE, "context"))
    columns: list[rrb.Container] = []
    planned = any(ep.has(L.PLAN_IMAGE) for ep in executions)
    for ep in executions:
        # Arrows without their labels: a label is wider than a column.
        cells: list[rrb.View] = [_view(ep, L.OBS_IMAGE, ep.label or ep.episode_id,
                                       labels=False)]
        shares = [4.0]
        if ep.has(L.PLAN_IMAGE):
            cells.append(_view(ep, L.PLAN_IMAGE, f"{ep.label} · waypoint"))
            shares.append(4.0)
        cells.append(_status(ep, f"{ep.label} · status"))
        shares.append(1.2 if ep.has(L.PLAN_IMAGE) or not planned else 5.2)
        columns.append(rrb.Vertical(*cells, row_shares=shares))
    # At most METHOD_COLUMNS methods a row, so that each frame stays large enough to read.
    rows = [rrb.Horizontal(*columns[k:k + L.METHOD_COLUMNS],
                           column_shares=[1.0] * len(columns[k:k + L.METHOD_COLUMNS]))
            for k in range(0, len(columns), L.METHOD_COLUMNS)]
    wide = min(len(columns), L.METHOD_COLUMNS)
    methods: rrb.Container = rows[0] if len(rows) == 1 else rrb.Vertical(*rows)
    frames = (rrb.Horizontal(rrb.Vertical(*left, row_shares=[4, 4][: len(left)]), methods,
                             column_shares=[1, wide]) if left else methods)
    plots: list[rrb.View] = [
        _plot("distance to goal (dot: the end)",
              [e for ep in executions for e in (f"{ep.root}/{L.DISTANCE}",
                                                f"{ep.root}/{L.FINAL_DISTANCE}")],
              "RightTop")]
    if planned:
        plots.append(_plot("tracked waypoint (index)",
                           [f"{ep.root}/{L.PLAN_WAYPOINT}" for ep in executions
                            if ep.has(L.PLAN_WAYPOINT)]))
    plots.append(rrb.TextLogView(origin=f"{L.ROOT}/{first.stream}",
                                 contents=[f"+ {ep.root}/{L.OUTCOME}" for ep in executions],
                                 name="outcomes"))
    return rrb.Vertical(frames, rrb.Horizontal(*plots), row_shares=[4 * len(rows), 1.3],
                        name=COMPARE_TAB)


def task_groups(executions: Sequence[EpisodeSummary]) -> list[list[EpisodeSummary]]:
    """Executions by task, tasks in order of first appearance (no task: one group each), each
    task's methods by label: the order of the report's rows (``inverse-only``, ``vpa``,
    ``vpa+final``, ``vpa+graph``, ...), not the order of their episode files."""
    groups: dict[str, list[EpisodeSummary]] = {}
    for ep in executions:
        groups.setdefault(ep.task or f"\0{ep.root}", []).append(ep)
    return [sorted(g, key=lambda ep: (ep.label or "", ep.episode_id)) for g in groups.values()]


def _task_tab(group: Sequence[EpisodeSummary], focus: Focus | None) -> rrb.Container:
    if len(group) == 1:
        return execution_tab(group[0], group[0].title)
    tabs = [compare_tab(group), *(execution_tab(ep, ep.label or ep.episode_id)
                                  for ep in group)]
    active = 0
    if focus is not None and focus.episode:
        active = next((k + 1 for k, ep in enumerate(group) if ep.root == focus.episode), 0)
    name = f"task {group[0].short_task}" if group[0].task else group[0].title
    return rrb.Tabs(*tabs, active_tab=active, name=name)


@dataclass(frozen=True)
class _Tabs:
    """What gets a tab: task groups, plans under review, dataset episodes (within max_tabs)."""

    groups: list[list[EpisodeSummary]]
    reviews: list[EpisodeSummary]
    others: list[EpisodeSummary]
    overview: bool

    @property
    def shown(self) -> int:
        return sum(len(g) for g in self.groups) + len(self.reviews) + len(self.others)


def _tabs(episodes: Sequence[EpisodeSummary], max_tabs: int) -> _Tabs:
    executions = [ep for ep in episodes if ep.is_execution and not ep.is_plan_review]
    reviews = [ep for ep in episodes if ep.is_plan_review]
    others = [ep for ep in episodes if not ep.is_execution]
    groups = task_groups(executions)[:max_tabs]
    reviews = reviews[: max(0, max_tabs - len(groups))]
    room = max(0, max_tabs - len(groups) - len(reviews))
    overview = len(others) > 1 and room > 1
    return _Tabs(groups, reviews, others[: room - overview], overview)


def make_blueprint(episodes: Sequence[EpisodeSummary], max_tabs: int = DEFAULT_MAX_TABS,
                   focus: Focus | None = None) -> rrb.Blueprint:
    """The blueprint of a replay of ``episodes`` (in replay order).

    Args:
        episodes: what was sent.
        max_tabs: at most this many top-level tabs (tasks, plans, overview, episodes).
        focus: the tab to open on (default: the first).
    """
    plan = _tabs(episodes, max_tabs)
    tabs: list[rrb.Container] = []
    roots: list[set[str]] = []  # the episodes of each tab, to find the focused one
    for group in plan.groups:
        tabs.append(_task_tab(group, focus))
        roots.append({ep.root for ep in group})
    names = short_ids([ep.episode_id for ep in plan.reviews])
    for ep in plan.reviews:
        tabs.append(plan_tab(ep, f"plan · {names[ep.episode_id]}"))
        roots.append({ep.root})
    others = [ep for ep in episodes if not ep.is_execution]
    names = short_ids([ep.episode_id for ep in others])
    if plan.overview:
        tabs.append(overview_tab(others, names))
        roots.append(set())
    for ep in plan.others:
        tabs.append(episode_tab(ep, names[ep.episode_id]))
        roots.append({ep.root})
    active = 0
    if focus is not None:
        picked = [g[0].root for g in plan.groups if g[0].task and g[0].task == focus.task]
        wanted = picked[0] if picked else focus.episode
        active = next((k for k, r in enumerate(roots) if wanted in r), 0)
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=active, name="vpa replay"),
        rrb.TimePanel(timeline=L.TIMELINE_STEP, state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        auto_views=False,
    )


def tab_count(episodes: Sequence[EpisodeSummary], max_tabs: int = DEFAULT_MAX_TABS) -> int:
    """How many episodes get a view of their own (the rest are only in the entity tree)."""
    return _tabs(episodes, max_tabs).shown
