"""What vpa knows about each simulated domain, in one profile per domain.

    p = profile("rope-moving")
    p.env                     # "rope-moving": the vpa.sim registry name (make_env(p.env))
    p.palette                 # the colours of its images (object check, redraw check)
    p.act                     # ActConfig fields of an evaluation: planner, budget, ...
    p.net_defaults("cigan", context=True)   # {"z_dim": 0, "recon_fg_share": 0.12}
    p.graph                   # GraphConfig fields: the rope's redraw check
    p.symmetries              # "d4" for the block domains (the tracker's augmentation)

Everything else asks the profile (:func:`profile`, or :func:`find` for a domain that may be
unknown: a converted real-robot dataset has none); no other module branches on a domain's
name or its image channels.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from types import MappingProxyType
from typing import Any

from vpa.errors import SpecError
from vpa.paper import (
    ROPE_MOVING_PLAUSIBLE,
    ROPE_MOVING_SUCCESS_OF_PLAUSIBLE,
    TABLE_I,
    TABLE_II,
    PaperRow,
)


@dataclass(frozen=True)
class Palette:
    """The colours of a domain's images and how many objects a frame should hold.

    Attributes:
        objects: colour (RGB, or one grey level for 1-channel images) of each object kind.
        others: colours that are not objects (table, walls, obstacles).
        expected: objects a valid frame holds.
        obstacles: those of ``others`` that a context image's obstacles have (the rope's);
            objects must not lie on them.
    """

    objects: tuple[tuple[int, ...], ...]
    others: tuple[tuple[int, ...], ...]
    expected: int
    obstacles: tuple[tuple[int, ...], ...] = ()


@dataclass(frozen=True)
class SuiteKind:
    """How a domain's evaluation suite is generated (:mod:`vpa.evaluate.suites`).

    Attributes:
        seed: the default seed (the committed file's).
        tasks: default number of tasks.
        env_params: ``make_env`` parameters (those of the matching recorder spec).
        min_distance_factor: start and goal at least this many success radii apart.
        wall_in_the_way: the start-goal segment must cross the wall (block-wall).
        scene_per_task: each task has its own obstacle placement (``reset_seed``), unseen in
            the recording, written into the task's env params.
        description: one line for the file.
    """

    seed: int
    tasks: int
    env_params: Mapping[str, Any]
    min_distance_factor: float = 1.0
    wall_in_the_way: bool = False
    scene_per_task: bool = False
    description: str = ""


def _frozen(d: Mapping[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(d))


@dataclass(frozen=True)
class DomainProfile:
    """One domain: how to build it, what its images look like, how vpa runs on it.

    Attributes:
        name: the domain's name (as episodes and tasks record it).
        env: its :func:`vpa.sim.make_env` registry name.
        paper_planner: the planner the paper used on it (interpolation for the blocks, A*
            for the rope); a method row names its planner only when it differs.
        act: :class:`vpa.act.ActConfig` fields of an evaluation on it (steps per waypoint
            and a step budget sized to its step length: block-wall moves 0.05 per axis and
            step, two-block 0.15 and one block at a time, the rope a whole drag).
        plan: :class:`vpa.plan.planner.PlanConfig` fields of its plans (waypoints).
        graph: :class:`vpa.plan.graph.GraphConfig` fields of its graph plans (the rope's
            redraw check).
        cigan_net: CIGAN config fields of its models (:meth:`net_defaults`).
        c3igan_net: the same for a context-conditional C3IGAN, over ``cigan_net``.
        symmetries: the plan tracker's augmentation (``vpa train tracker``): ``d4`` where
            the table looks the same turned or mirrored, else ``none``.
        top_down: the camera looks straight down on the table's centre, x right and y up
            (:class:`vpa.sim.render.TopDownCamera`): ``d4`` can be used at all.
        plan_checks: an execution's first plan is judged by the rope's plausibility checks
            (:mod:`vpa.plan.checks`).
        distance: how :meth:`vpa.sim.Env.distance` measures states: ``l2`` (the norm of the
            difference) or ``mean_link_l2`` (the mean per-link distance of the rope).
        suite: how its evaluation suite is generated.
        paper_table: the paper's rows for it (empty: no table).
        paper_table_name: the table's name in the paper.
        paper_notes: the paper's other numbers for it, by name.
    """

    name: str
    env: str
    paper_planner: str
    act: Mapping[str, Any]
    suite: SuiteKind
    plan: Mapping[str, Any] = field(default_factory=lambda: _frozen({}))
    graph: Mapping[str, Any] = field(default_factory=lambda: _frozen({}))
    cigan_net: Mapping[str, Any] = field(default_factory=lambda: _frozen({}))
    c3igan_net: Mapping[str, Any] = field(default_factory=lambda: _frozen({}))
    symmetries: str = "none"
    top_down: bool = True
    plan_checks: bool = False
    distance: str = "l2"
    paper_table: tuple[PaperRow, ...] = ()
    paper_table_name: str = ""
    paper_notes: Mapping[str, float] = field(default_factory=lambda: _frozen({}))

    @property
    def palette(self) -> Palette:
        """The colours of its images (read from the simulator's modules on first use)."""
        return _palettes()[self.name]

    def net_defaults(self, model: str, *, context: bool = False) -> dict[str, Any]:
        """Model config fields of ``model`` (a registry name) for this domain's data.

        Args:
            model: ``cigan``, ``inverse``, ...
            context: the CIGAN is context-conditional (a C3IGAN).
        """
        if model != "cigan":
            return {}
        return {**self.cigan_net, **(self.c3igan_net if context else {})}

    def paper_row(self, label: str) -> PaperRow | None:
        """The paper's row for our method ``label``, or None."""
        return next((row for row in self.paper_table if row.label == label), None)


_BLOCK_ACT = {"planner": "interpolate", "waypoints": 16}
# The balanced reconstruction term paints the thin rope ~3x its area at the block domains'
# share 0.5; 0.05 (a CIGAN) and 0.12 (a C3IGAN) are the shares at which G redraws the
# recorded frames at the rope's area (docs/findings.md, "The foreground's share of the
# reconstruction"). The paper drops z for the rope. Moot without the term (recon_weight 0).
_ROPE_NET = _frozen({"z_dim": 0, "recon_fg_share": 0.05})
_ROPE_C3_NET = _frozen({"recon_fg_share": 0.12})
# The rope's graph plans: redraw each waypoint and search again around nodes G draws wrong.
_ROPE_GRAPH = _frozen({"redraw_retries": 20})
_ROPE_ACT = _frozen({"steps_per_waypoint": 2, "max_steps": 40})

PROFILES: Mapping[str, DomainProfile] = _frozen({p.name: p for p in (
    DomainProfile(
        name="two-block", env="two-block",
        paper_planner="interpolate",
        act=_frozen({"steps_per_waypoint": 2, "max_steps": 60}),
        plan=_frozen({"waypoints": 16}),
        symmetries="d4",
        suite=SuiteKind(9001, 50, _frozen({"renderer": "numpy"}),
                        description="Table I: random start/goal pairs not in the data"),
        paper_table=TABLE_I, paper_table_name="Table I"),
    DomainProfile(
        name="block-wall", env="block-wall",
        paper_planner="interpolate",
        act=_frozen({"steps_per_waypoint": 3, "max_steps": 120}),
        plan=_frozen({"waypoints": 16}),
        symmetries="d4",
        suite=SuiteKind(9002, 20, _frozen({"wall": "fixed"}), wall_in_the_way=True,
                        description="Table II: start/goal pairs with the wall in the way"),
        paper_table=TABLE_II, paper_table_name="Table II"),
    DomainProfile(
        name="rope-static", env="rope-static", paper_planner="astar",
        act=_ROPE_ACT, graph=_ROPE_GRAPH, cigan_net=_ROPE_NET, c3igan_net=_ROPE_C3_NET,
        distance="mean_link_l2", plan_checks=True,
        suite=SuiteKind(9003, 20, _frozen({"n_links": 20}), min_distance_factor=2.0,
                        description="rope among static obstacles: start/goal pairs")),
    DomainProfile(
        name="rope-moving", env="rope-moving", paper_planner="astar",
        act=_ROPE_ACT, graph=_ROPE_GRAPH, cigan_net=_ROPE_NET, c3igan_net=_ROPE_C3_NET,
        distance="mean_link_l2", plan_checks=True,
        suite=SuiteKind(9004, 20, _frozen({"n_links": 20}), min_distance_factor=2.0,
                        scene_per_task=True,
                        description="rope among moving obstacles: each task an obstacle "
                                    "placement unseen in training"),
        paper_notes=_frozen({"plausible_plans": ROPE_MOVING_PLAUSIBLE,
                             "success_of_plausible": ROPE_MOVING_SUCCESS_OF_PLAUSIBLE})),
)})
"""Every known domain's profile, by name."""

DOMAIN_NAMES: tuple[str, ...] = tuple(PROFILES)


@cache
def _palettes() -> dict[str, Palette]:
    # The colours live with the renderers; importing them pulls in the simulator, which a
    # command's flags do not need.
    from vpa.sim import block_wall, blocks, rope, two_block

    the_rope = Palette(objects=((rope.ROPE_LEVEL,),),
                       others=((rope.BACKGROUND_LEVEL,), (rope.OBSTACLE_LEVEL,)), expected=1,
                       obstacles=((rope.OBSTACLE_LEVEL,),))
    return {"two-block": Palette(objects=two_block.BLOCK_RGBS, others=(blocks.TABLE_RGB,),
                                 expected=2),
            "block-wall": Palette(objects=(block_wall.BLOCK_RGB,),
                                  others=(blocks.TABLE_RGB, block_wall.WALL_RGB), expected=1),
            "rope-static": the_rope, "rope-moving": the_rope}


GENERIC_ACT: Mapping[str, Any] = _frozen({"steps_per_waypoint": 1, "max_steps": 100})
"""ActConfig fields for a domain vpa does not know (one step per waypoint, 100 steps)."""
GENERIC_GRAPH: Mapping[str, Any] = _frozen({"redraw_retries": 0})
"""GraphConfig fields for a domain vpa does not know (no redraw check)."""


def act_defaults(name: str) -> dict[str, Any]:
    """The ActConfig fields a run on domain ``name`` takes where they are unset."""
    p = PROFILES.get(name)
    return {**GENERIC_ACT, **(p.act if p is not None else {})}


def graph_defaults(name: str) -> dict[str, Any]:
    """The GraphConfig fields a plan on domain ``name`` takes where they are unset."""
    p = PROFILES.get(name)
    return {**GENERIC_GRAPH, **(p.graph if p is not None else {})}


def profile(name: str) -> DomainProfile:
    """The profile of domain ``name``.

    Raises:
        SpecError: an unknown domain, naming the known ones.
    """
    if name not in PROFILES:
        raise SpecError(f"unknown domain {name!r}; domains are {', '.join(DOMAIN_NAMES)}")
    return PROFILES[name]


def find(name: str) -> DomainProfile | None:
    """The profile of domain ``name``, or None for a domain vpa does not know (a converted
    recording: its images are judged without a palette)."""
    return PROFILES.get(name)
