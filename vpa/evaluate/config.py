"""The settings of one evaluation (:func:`vpa.evaluate.run.evaluate`): plain data,
importable without torch (the command line reads them for its flags).

    cfg = EvalConfig.from_dict({"suite": "block-wall", "out": "runs/eval-bw",
                                "cigan": "runs/c", "inverse": "runs/i",
                                "act": {"plan": {"graph": {"redraw_retries": 20}}}})
    cfg = cfg.override(["act.max_steps=80", "rl.iterations=20"])
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Self

from vpa.act.config import ActConfig
from vpa.baselines.config import FQIConfig
from vpa.config import Config, Device, Preset, bounded
from vpa.evaluate.methods import BEST, INVERSE_ONLY, VPA, Method, parse_methods

DEFAULT_METHODS = (BEST, INVERSE_ONLY)
"""What ``vpa eval`` runs without ``--methods``: the best configuration measured and the
paper's inverse-only baseline."""


@dataclass(frozen=True)
class EvalConfig(Config):
    """One evaluation run.

    Attributes:
        suite: a suite file or kind (``two-block``, ``block-wall``, ``rope-static``,
            ``rope-moving``; see :mod:`vpa.evaluate.suites`).
        methods: method names (:mod:`vpa.evaluate.methods`), e.g. ``["vpa", "vpa:hand",
            "inverse-only", "batch-rl:positions,real-r,2k"]``; the default is the best
            configuration measured (``best``: a graph plan, tracked from G's images where the
            tracker was trained on them, then the final approach) and inverse-only.
        out: the run folder.
        cigan / inverse / classifier: run directories of the models (``vpa train``);
            ``vpa`` needs the CIGAN and the inverse model, ``inverse-only`` the inverse model.
        goal_inverse: a second inverse-model run that acts toward the real goal image
            (``inverse-only`` and the final approach); ``inverse`` then tracks the plans'
            waypoints ("" : ``inverse`` does both).
        vae: the VAE run of the image batch-RL variants.
        dataset: the labelled dataset batch RL learns from.
        tasks: the first N tasks of the suite (0: all).
        hand_candidates: candidate plans executed per task by ``vpa:hand`` (0: every one
            the planner makes, ``act.plan.samples``; 1 for a model without noise).
        seed: seeds planning and the batch-RL fits (the same for every task).
        device: where the models run: ``cpu``, ``cuda`` or ``auto``.
        threads: torch CPU threads (0: torch's default).
        report: write ``report.{json,md}`` at the end.
        figure: draw ``report.png`` too.
        rl_preset: the FQI schedule preset (``debug``, ``small``, ``paper``).
        act: the execution settings of every task (unset counts and budgets: the domain's,
            :attr:`vpa.domains.DomainProfile.act`); each method sets ``method``,
            ``final_approach``, ``plan.planner`` and ``plan.select``, and ``seed`` sets
            ``plan.seed``.
        rl: the batch-RL fitting schedule (a table: its fields over ``rl_preset``'s; unset:
            the preset's, seeded with ``seed``).
    """

    suite: str
    methods: tuple[str, ...] = DEFAULT_METHODS
    out: str = ""
    cigan: str = ""
    inverse: str = ""
    classifier: str = ""
    goal_inverse: str = ""
    vae: str = ""
    dataset: str = ""
    tasks: int = bounded(0, ge=0)
    hand_candidates: int = bounded(0, ge=0)
    seed: int = bounded(0, ge=0)
    device: Device = Device.CPU
    threads: int = bounded(0, ge=0)
    report: bool = True
    figure: bool = True
    rl_preset: Preset = Preset.SMALL
    act: ActConfig = field(default_factory=ActConfig)
    rl: FQIConfig | None = None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "") -> Self:
        """A config from (partial, nested) data; an ``rl`` table's fields go over
        ``rl_preset``'s schedule (seeded with ``seed``).

        Raises:
            SpecError: an unknown key (listing the valid keys at that level), or a bad value.
        """
        if isinstance(data, Mapping) and isinstance(data.get("rl"), Mapping):
            preset = str(data.get("rl_preset", "small"))
            base = FQIConfig.preset(preset).to_dict() if preset in FQIConfig.PRESET_TABLE else {}
            data = {**data, "rl": {**base, "seed": data.get("seed", 0), **data["rl"]}}
        return super().from_dict(data, where)

    def problems(self) -> list[str]:
        """A missing run folder, unknown presets, and the runs the methods need."""
        found = []
        if not self.out:
            found.append("out must be set (the run folder: --out DIR)")
        if found:
            return found
        methods = parse_methods(list(self.methods))
        needs = {"cigan": any(m.kind == VPA for m in methods),
                 "inverse": any(m.kind in (VPA, INVERSE_ONLY) for m in methods),
                 "dataset": any(m.is_batch_rl for m in methods)}
        missing = [k for k, need in needs.items() if need and not getattr(self, k)]
        if missing:
            found.append(f"methods {[m.name for m in methods]} need "
                         + ", ".join(f"--{k} RUN" if k != "dataset" else "--dataset DIR"
                                     for k in missing))
        return found

    @property
    def parsed_methods(self) -> list[Method]:
        """The methods, parsed and expanded."""
        return parse_methods(list(self.methods))

    @property
    def fqi(self) -> FQIConfig:
        """The batch-RL schedule that runs: ``rl``, else ``rl_preset``'s seeded with ``seed``."""
        if self.rl is not None:
            return self.rl
        return FQIConfig.preset(self.rl_preset).replace(seed=self.seed)
