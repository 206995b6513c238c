"""The settings of one execution (:func:`vpa.act.loop.run_task`): plain data, importable
without torch (the command line reads them for its flags).

    cfg = ActConfig()                               # the best configuration measured
    cfg = ActConfig.preset("paper")                 # the paper's VPA (its planner: paper_config)
    cfg = ActConfig().override(["plan.graph.redraw_retries=20", "max_steps=80"])
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from vpa import domains
from vpa.config import Config, bounded
from vpa.errors import PlanError
from vpa.plan.config import GRAPH_PLANNERS, PlanConfig, PlannerKind

if TYPE_CHECKING:
    from vpa.act.runs import Models


class ActMethod(enum.StrEnum):
    """How an execution acts."""

    VPA = "vpa"
    """Plan, then track the plan."""
    INVERSE_ONLY = "inverse-only"
    """Act toward the goal image alone (the paper's baseline)."""


METHODS = tuple(m.value for m in ActMethod)


class Switch(enum.StrEnum):
    """On, off, or decided by the models (``auto``); ``true``/``false`` read as on/off."""

    AUTO = "auto"
    ON = "on"
    OFF = "off"

    @classmethod
    def _missing_(cls, value: object) -> Switch | None:
        if isinstance(value, bool):  # a TOML true/false
            return cls.ON if value else cls.OFF
        return None


def _best_plan() -> PlanConfig:
    return PlanConfig(planner=PlannerKind.GRAPH)


@dataclass(frozen=True)
class ActConfig(Config):
    """One execution's settings. The defaults are the best configuration measured: a graph
    plan, tracked from G's images where the tracker was trained on them, then the final
    approach (``preset("paper")``: the paper's VPA).

    Attributes:
        method: ``vpa`` (plan, then track the plan) or ``inverse-only`` (track the goal).
        steps_per_waypoint: inverse-model steps toward each waypoint (unset: the domain's,
            :attr:`vpa.domains.DomainProfile.act`; 1 for a domain vpa does not know).
        replan: replan from each new observation (True) or advance on the plan (False).
        max_steps: step budget, actions (unset: the domain's; 100 for an unknown domain).
        stop_at_success: stop as soon as the state is within the success threshold (True), or
            run on to the end of the plan / the budget, so that the final distance measures
            how close the method gets (the paper's L2 column).
        final_approach: VPA only: once the plan is tracked, spend the steps left acting
            toward the real goal image (False: stop at the plan's end, as the paper; not in
            the paper).
        reconstruct_observation: VPA only (ours): track an imagined plan's waypoints from the
            CIGAN's image of the observation, G(z, Q(o), Q(o)) with the plan's z, so that both
            images the inverse model compares are G's (a plan of recorded frames,
            ``graph-frames``, is tracked from the real observation). ``auto``: on when the
            inverse model was trained on the CIGAN's image pairs (``--cigan-images both``, a
            tracker), else off.
        plan: the planner's settings (``plan.planner``, ``plan.samples``, ``plan.select``,
            ``plan.seed``, ``plan.graph.redraw_retries``, ...).
    """

    method: ActMethod = ActMethod.VPA
    steps_per_waypoint: int | None = bounded(None, ge=1)
    replan: bool = False
    max_steps: int | None = bounded(None, ge=1)
    stop_at_success: bool = True
    final_approach: bool = True
    reconstruct_observation: Switch = Switch.AUTO
    plan: PlanConfig = field(default_factory=_best_plan)

    @property
    def seed(self) -> int:
        """The planning seed (``plan.seed``; each replan uses seed + 1009·plan count)."""
        return self.plan.seed

    @property
    def budget(self) -> int:
        """``max_steps`` of a config resolved for a domain (:meth:`for_domain`)."""
        return _resolved(self.max_steps, "max_steps")

    @property
    def per_waypoint(self) -> int:
        """``steps_per_waypoint`` of a config resolved for a domain (:meth:`for_domain`)."""
        return _resolved(self.steps_per_waypoint, "steps_per_waypoint")

    def for_domain(self, domain: str) -> ActConfig:
        """This config with the settings left unset taken from ``domain``'s profile."""
        unset = {k: v for k, v in domains.act_defaults(domain).items()
                 if getattr(self, k) is None}
        out = self.replace(**unset) if unset else self
        plan = out.plan.for_domain(domain)
        return out if plan == out.plan else out.replace(plan=plan)

    def for_models(self, models: Models) -> ActConfig:
        """This config with ``reconstruct_observation=auto`` decided by the inverse model:
        on for a tracker trained on the CIGAN's image pairs."""
        if self.reconstruct_observation is not Switch.AUTO:
            return self
        on = self.method is ActMethod.VPA and models.tracker_draws_both
        return self.replace(reconstruct_observation=Switch.ON if on else Switch.OFF)

    def describe(self) -> str:
        """One line: which configuration runs."""
        if self.method is ActMethod.INVERSE_ONLY:
            return f"inverse-only (max_steps {self.max_steps})"
        p = self.plan
        parts = [f"planner {p.planner.value}", f"{p.samples} samples, select {p.select}"]
        if p.planner in GRAPH_PLANNERS and p.graph.redraw_retries:
            parts.append(f"redraw_retries {p.graph.redraw_retries}")
        parts += [f"final_approach {'on' if self.final_approach else 'off'}",
                  f"reconstruct_observation {self.reconstruct_observation.value}",
                  f"steps_per_waypoint {self.steps_per_waypoint}",
                  f"max_steps {self.max_steps}"]
        if self.replan:
            parts.append("replan")
        return "vpa: " + ", ".join(parts)


def _resolved(value: int | None, name: str) -> int:
    if value is None:
        raise PlanError(f"act config: {name} is unset; resolve the config for the task's "
                        "domain first (ActConfig.for_domain)")
    return value


def _paper_act() -> ActConfig:
    # The planner is the domain's (interpolation for the blocks, A* for the rope): see
    # :func:`paper_config`.
    return ActConfig(final_approach=False, reconstruct_observation=Switch.OFF,
                     plan=PlanConfig(planner=PlannerKind.INTERPOLATE))


ActConfig.PRESET_TABLE = {"best": ActConfig(), "paper": _paper_act()}


def paper_config(domain: str, base: ActConfig | None = None) -> ActConfig:
    """The paper's VPA on ``domain``: its planner, no final approach, the real observation.

    Args:
        domain: the domain (its :attr:`~vpa.domains.DomainProfile.paper_planner`).
        base: the other settings (default: the defaults).
    """
    base = base or ActConfig()
    p = domains.find(domain)
    planner = p.paper_planner if p is not None else PlannerKind.INTERPOLATE.value
    return base.replace(final_approach=False, reconstruct_observation=Switch.OFF,
                        plan=base.plan.replace(planner=planner))
