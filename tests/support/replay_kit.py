"""Replay test helpers: domain-shaped synthetic episodes and a reader of saved ``.rrd`` files.

Episodes are written through :class:`EpisodeWriter` (the shared ``make_episode`` factory for the
generic ones, :func:`write_rope`, :func:`write_two_block`, :func:`write_execution` for the
shapes replay draws specially). Saved replays are read back with Rerun's own reader
(``rerun.chunk.RrdReader``), never by trusting that a file exists.
"""

from __future__ import annotations

import uuid
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from vpa.constants import (
    STREAM_EXECUTION,
    STREAM_LABELLED,
    TOPIC_CONTEXT,
    TOPIC_GOAL_IMAGE,
    TOPIC_PLAN_IMAGE,
    TOPIC_TRACKER_IMAGE,
)
from vpa.log import EpisodeFacts, EpisodeWriter

T0_NS = 1_700_000_000_000_000_000
STEP_NS = 50_000_000


def frame(step: int, size: int = 16, channels: int = 3, salt: int = 0) -> np.ndarray:
    """A deterministic uint8 image."""
    y, x, c = np.meshgrid(np.arange(size), np.arange(size), np.arange(channels), indexing="ij")
    return ((step * 29 + y * 7 + x * 5 + c * 50 + salt * 13) % 256).astype(np.uint8)


def write_rope(folder: Path, episode_id: str = "rope-0", steps: int = 4,
               env_params: dict[str, Any] | None = None) -> Path:
    """A labelled rope episode: one-channel frames, a context image, grasp/drop actions."""
    facts = EpisodeFacts(
        episode_id=episode_id, stream=STREAM_LABELLED, domain="rope-static", source="sim",
        env_params={"table_size_m": 1.0} if env_params is None else env_params,
        action_names=("grasp_x_m", "grasp_y_m", "drop_x_m", "drop_y_m"),
        state_names=("link0_x_m", "link0_y_m"), image_shape=(16, 16, 1), created_ns=T0_NS)
    with EpisodeWriter(folder, facts) as ep:
        ep.image(0, frame(900, channels=1), TOPIC_CONTEXT, log_time_ns=T0_NS)
        for t in range(steps):
            now = T0_NS + t * STEP_NS
            ep.image(t, frame(t, channels=1), log_time_ns=now)
            ep.state(t, [0.1 * t, -0.1 * t], log_time_ns=now)
            if t < steps - 1:
                ep.action(t, rope_action(t), log_time_ns=now)
    return ep.path


def rope_action(t: int) -> list[float]:
    """The grasp/drop action written at step t."""
    return [-0.25, 0.25, -0.25 + 0.1 * t, 0.0]


def write_two_block(folder: Path, episode_id: str = "tb-0", steps: int = 4) -> Path:
    """A labelled two-block episode on a 1.5 m table; action t moves block t % 2."""
    facts = EpisodeFacts(
        episode_id=episode_id, stream=STREAM_LABELLED, domain="two-block", source="sim",
        env_params={"table_size_m": 1.5}, action_names=("block", "dx_m", "dy_m"),
        state_names=("block0_x_m", "block0_y_m", "block1_x_m", "block1_y_m"),
        image_shape=(64, 64, 3), created_ns=T0_NS)
    with EpisodeWriter(folder, facts) as ep:
        for t in range(steps):
            now = T0_NS + t * STEP_NS
            ep.image(t, frame(t, size=64), log_time_ns=now)
            ep.state(t, two_block_state(t), log_time_ns=now)
            if t < steps - 1:
                ep.action(t, [t % 2, 0.03, -0.015], log_time_ns=now)
    return ep.path


def two_block_state(t: int) -> list[float]:
    """The state written at step t."""
    return [-0.375 + 0.01 * t, 0.0, 0.375, 0.375]


@dataclass(frozen=True)
class ExecutionShape:
    """What :func:`write_execution` wrote."""

    steps: int
    plans: dict[int, int]  # plan id → start step
    waypoints: int
    candidates: int


def write_execution(folder: Path, episode_id: str = "exec-0", steps: int = 10,
                    replan_at: tuple[int, ...] = (0, 4), waypoints: int = 6,
                    candidates: int = 2, seed: int = 0, tracker: bool = False,
                    task: str = "", method: str = "", done: bool = False,
                    steps_per_waypoint: int | None = None) -> tuple[Path, ExecutionShape]:
    """An execution following the act-loop convention of :mod:`vpa.replay`.

    At each step of ``replan_at`` a plan (ids 0, 1, ...) is adopted: a ``replan`` event, its
    ``waypoints`` images and latents logged at once, and scores for it and for ``candidates``
    rejected plans (ids 100+). A ``distance`` event every step; the goal at step 0. With
    ``tracker``, what the tracker was given at each step (``/tracker/image``, frame 500 + t).
    ``task``/``method``: the facts ``vpa eval`` writes (``extra.task.task_id``,
    ``extra.evaluation.method``); ``done``: a final ``done`` event (success, the last
    distance); ``steps_per_waypoint``: put in each ``replan`` event's detail.
    """
    extra: dict[str, Any] = {}
    if task:
        extra["task"] = {"task_id": task}
    if method:
        extra["method"] = "vpa"
        extra["evaluation"] = {"method": method, "candidate": -1}
    detail: dict[str, Any] = ({} if steps_per_waypoint is None
                              else {"steps_per_waypoint": steps_per_waypoint})
    facts = EpisodeFacts(
        episode_id=episode_id, stream=STREAM_EXECUTION, domain="block-wall", source="act",
        seed=seed, env_params={"table_size_m": 1.6}, action_names=("dx_m", "dy_m"),
        state_names=("block_x_m", "block_y_m"), image_shape=(16, 16, 3), created_ns=T0_NS,
        extra=extra)
    plans: dict[int, int] = {}
    with EpisodeWriter(folder, facts) as ep:
        ep.image(0, frame(999, salt=seed), TOPIC_GOAL_IMAGE, log_time_ns=T0_NS)
        for t in range(steps):
            now = T0_NS + t * STEP_NS
            if t in replan_at:
                plan = len(plans)
                plans[plan] = t
                ep.event(t, "replan", {"plan": plan, **detail}, log_time_ns=now)
                for i in range(waypoints):
                    ep.image(t, frame(100 * (plan + 1) + i, salt=seed), TOPIC_PLAN_IMAGE,
                             log_time_ns=now)
                    ep.plan_latent(t, plan, i, np.full(3, i, np.float32), log_time_ns=now)
                ep.plan_score(t, plan, "score", 1.0 + plan, log_time_ns=now)
                for c in range(candidates):
                    ep.plan_score(t, 100 + 10 * plan + c, "score", 5.0 + c, log_time_ns=now)
            ep.image(t, frame(t, salt=seed), log_time_ns=now)
            if tracker:
                ep.image(t, frame(500 + t, salt=seed), TOPIC_TRACKER_IMAGE, log_time_ns=now)
            ep.state(t, [0.05 * t, 0.0], log_time_ns=now)
            ep.event(t, "distance", {"distance": distance_at(t)}, log_time_ns=now)
            if t < steps - 1:
                ep.action(t, [0.05, 0.0], log_time_ns=now)
        end = T0_NS + (steps - 1) * STEP_NS
        ep.event(steps - 1, "success", {"distance": distance_at(steps - 1)}, log_time_ns=end)
        if done:
            ep.event(steps - 1, "done", {"success": True, "final_distance": distance_at(steps - 1),
                                         "steps": steps - 1, "reason": "success"},
                     log_time_ns=end)
    return ep.path, ExecutionShape(steps, plans, waypoints, candidates)


def distance_at(t: int) -> float:
    """Distance to goal logged at step t."""
    return 2.0 / (1 + t)


# --- reading a saved replay back ----------------------------------------------------------


@dataclass
class View:
    """One view of the saved blueprint."""

    kind: str
    name: str
    origin: str
    contents: list[str] = field(default_factory=list)


@dataclass
class Container:
    """One container of the saved blueprint (kind: Tabs, Horizontal, Vertical or Grid)."""

    kind: str
    name: str
    contents: list[str]  # child paths: ``container/<id>`` or ``view/<id>``
    col_shares: list[float]
    row_shares: list[float]
    active_tab: str
    grid_columns: int


@dataclass(frozen=True)
class Placed:
    """A view of the opening layout and its share of the window's width and height."""

    view: View
    width: float
    height: float


@dataclass
class Rrd:
    """A saved replay as Rerun reads it: rows per entity and the blueprint's views."""

    path: Path
    application_id: str
    recording_id: str
    batches: dict[str, list[Any]]  # entity path → its chunks' record batches
    static: set[str]
    views: list[View]
    containers: list[str]  # display names of containers (tabs)
    tree: dict[str, Container] = field(default_factory=dict)  # ``container/<id>`` → it
    view_at: dict[str, View] = field(default_factory=dict)  # ``view/<id>`` → it
    root: str = ""  # the viewport's root container

    def opening(self) -> list[Placed]:
        """The views the viewer shows when it opens (active tabs only), with their shares."""
        out: list[Placed] = []

        def walk(path: str, w: float, h: float) -> None:
            if path in self.view_at:
                out.append(Placed(self.view_at[path], w, h))
                return
            c = self.tree[path]
            n = len(c.contents)
            if c.kind == "Tabs":
                if n:
                    walk(c.active_tab or c.contents[0], w, h)
                return
            if c.kind == "Grid":
                cols = c.grid_columns or n
                rows = -(-n // cols)
                for child in c.contents:
                    walk(child, w / cols, h / rows)
                return
            shares = (c.col_shares if c.kind == "Horizontal" else c.row_shares) or [1.0] * n
            for child, share in zip(c.contents, shares, strict=True):
                part = share / sum(shares)
                walk(child, w * part, h) if c.kind == "Horizontal" else walk(child, w, h * part)

        walk(self.root, 1.0, 1.0)
        return out

    @property
    def entities(self) -> set[str]:
        """Every entity with data (Rerun's own /__properties left out)."""
        return {e for e in self.batches if not e.startswith("/__")}

    def rows(self, entity: str) -> int:
        """Rows of an entity over all its temporal chunks (static ones: see ``static``)."""
        return sum(b.num_rows for b in self.batches.get(entity, []) if "step" in b.schema.names)

    def column(self, entity: str, name: str) -> list[Any]:
        """A column (a timeline or a component, e.g. ``Scalars:scalars``), rows in order.

        Chunks without that column (the static styling of a series) are left out.
        """
        out: list[Any] = []
        for b in self.batches.get(entity, []):
            if name not in b.schema.names:
                continue
            col = b.column(name)
            if pa.types.is_timestamp(col.type):
                col = col.cast(pa.int64())
            out += col.to_pylist()
        return out

    def timelines(self, entity: str) -> set[str]:
        """Timelines of an entity."""
        names: set[str] = set()
        for b in self.batches.get(entity, []):
            names |= {f.name for f in b.schema
                      if (f.metadata or {}).get(b"rerun:kind") == b"index"}
        return names

    def scalars(self, entity: str) -> list[float]:
        """The values of a Scalars entity."""
        return [v[0] for v in self.column(entity, "Scalars:scalars")]

    def steps(self, entity: str) -> list[int]:
        """The ``step`` of each row."""
        return self.column(entity, "step")


def read_rrd(path: Path) -> Rrd:
    """Load a saved replay with Rerun's reader."""
    reader = RrdReader(path)
    recordings = reader.recordings()
    assert len(recordings) == 1, recordings
    batches: dict[str, list[Any]] = defaultdict(list)
    static = set()
    for chunk in reader.stream(store=recordings[0]):
        batches[chunk.entity_path].append(chunk.to_record_batch())
        if chunk.is_static:
            static.add(chunk.entity_path)
    views: dict[str, View] = {}
    contents: dict[str, list[str]] = {}
    containers = []
    tree: dict[str, Container] = {}
    root = ""
    kinds = {1: "Tabs", 2: "Horizontal", 3: "Vertical", 4: "Grid"}
    blueprints = reader.blueprints()
    assert len(blueprints) == 1, blueprints
    for chunk in reader.stream(store=blueprints[0]):
        b = chunk.to_record_batch()
        cols = {n: b.column(n).to_pylist()[-1] for n in b.schema.names
                if n.startswith(("ViewBlueprint:", "ViewContents:", "ContainerBlueprint:",
                                 "ViewportBlueprint:"))}
        key = chunk.entity_path.lstrip("/")
        if chunk.entity_path.endswith("/ViewContents"):
            contents[key.rsplit("/", 1)[0]] = cols["ViewContents:query"]
        elif "ViewBlueprint:space_origin" in cols:
            views[key] = View(cols["ViewBlueprint:class_identifier"][0],
                              (cols.get("ViewBlueprint:display_name") or [""])[0],
                              cols["ViewBlueprint:space_origin"][0])
        elif "ContainerBlueprint:container_kind" in cols:
            name = (cols.get("ContainerBlueprint:display_name") or [""])[0]
            if name:
                containers.append(name)
            tree[key] = Container(
                kinds[cols["ContainerBlueprint:container_kind"][0]], name,
                list(cols.get("ContainerBlueprint:contents") or []),
                list(cols.get("ContainerBlueprint:col_shares") or []),
                list(cols.get("ContainerBlueprint:row_shares") or []),
                (cols.get("ContainerBlueprint:active_tab") or [""])[0],
                int((cols.get("ContainerBlueprint:grid_columns") or [0])[0]))
        elif "ViewportBlueprint:root_container" in cols:
            root_id = bytes(cols["ViewportBlueprint:root_container"][0])
            root = f"container/{uuid.UUID(bytes=root_id)}"
    for key, view in views.items():
        view.contents = contents.get(key, [])
    return Rrd(path, recordings[0].application_id, recordings[0].recording_id, dict(batches),
               static, list(views.values()), containers, tree, views, root)
