"""The trained models an execution uses, loaded from run directories, with their provenance.

    models = Models.load("runs/bw-cigan", "runs/bw-inverse", "runs/bw-classifier")
    models.provenance   # {"cigan": {"path": ..., "index_hash": ..., ...}, "inverse": ..., ...}

``--model RUN[,INVERSE_RUN[,CLASSIFIER_RUN]]`` on the command line is the same triple.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from vpa.errors import ModelError
from vpa.models.cigan import CIGAN
from vpa.models.classifier import TransitionClassifier
from vpa.models.inverse import InverseModel
from vpa.plan.graph import GraphConfig, LatentGraph, graph_for_run

ROLES = ("cigan", "inverse", "classifier", "goal_inverse")
_PROVENANCE = "provenance.json"


def run_provenance(run_dir: str | Path) -> dict[str, Any]:
    """Path, model name and dataset of a run directory (from its ``provenance.json``).

    Returns:
        ``{"path", "model", "index_hash", "dataset", "domain", "seed"}``; values the run
        does not record are "" (or -1 for the seed). A run trained on a CIGAN's images
        (``--cigan``) adds ``cigan_checkpoint_sha256`` and ``cigan_images`` (``target`` or
        ``both``).
    """
    run = Path(run_dir)
    prov: dict[str, Any] = {}
    if (run / _PROVENANCE).is_file():
        prov = json.loads((run / _PROVENANCE).read_text())
    model = ""
    if (run / "model.json").is_file():
        model = str(json.loads((run / "model.json").read_text()).get("name", ""))
    out = {"path": str(run.resolve()), "model": model,
           "index_hash": str(prov.get("index_hash", "")), "dataset": str(prov.get("dataset", "")),
           "domain": str(prov.get("domain", "")), "seed": int(prov.get("seed", -1))}
    if prov.get("cigan_checkpoint_sha256"):
        config: dict[str, Any] = {}
        if (run / "config.json").is_file():
            config = json.loads((run / "config.json").read_text())
        out["cigan_checkpoint_sha256"] = str(prov["cigan_checkpoint_sha256"])
        out["cigan_images"] = str(config.get("cigan_images", "target"))
    return out


def _load(run: str, role: str, cls: type, device: str) -> Any:
    from vpa.train.checkpoint import load_model

    model = load_model(run, map_location=device)
    if not isinstance(model, cls):
        raise ModelError(f"{run}: holds a {type(model).__name__}, but the {role} run must hold "
                         f"a {cls.__name__}; check the order of --model CIGAN,INVERSE,CLASSIFIER")
    return model.eval()


@dataclass
class Models:
    """The CIGAN (planning), the inverse model (acting), the classifier (scoring, pruning).

    Attributes:
        cigan: the generative model, or None (inverse-only runs, executing a reviewed plan).
        inverse: the inverse dynamics model; it tracks the plan's (imagined) waypoints.
        classifier: the transition classifier, or None (then plan scores use c = 0).
        goal_inverse: a second inverse model that acts toward the *real* goal image (the
            inverse-only baseline and VPA's final approach), or None: ``inverse`` does. Ours,
            not in the paper: an inverse model trained on imagined targets (``vpa train
            inverse --cigan``) tracks imagined waypoints better and real images worse.
        provenance: per role present, :func:`run_provenance` of its run directory.
        device: where the models live.
    """

    cigan: CIGAN | None
    inverse: InverseModel
    classifier: TransitionClassifier | None = None
    provenance: dict[str, dict[str, Any]] = field(default_factory=dict)
    device: str = "cpu"
    goal_inverse: InverseModel | None = None
    _graphs: dict[tuple[Any, ...], LatentGraph] = field(default_factory=dict, repr=False)

    @classmethod
    def load(cls, cigan: str | None, inverse: str, classifier: str | None = None,
             device: str = "cpu", goal_inverse: str | None = None) -> Models:
        """Load the models from run directories (their last checkpoints).

        Args:
            cigan: CIGAN run directory, or None.
            inverse: inverse-model run directory.
            classifier: classifier run directory, or None.
            device: ``cpu`` or ``cuda``.
            goal_inverse: inverse-model run that acts toward the real goal image, or None.

        Raises:
            ModelError: a run is missing, holds another model, or the models disagree on
                image channels.
        """
        if device == "cuda" and not torch.cuda.is_available():
            raise ModelError("device 'cuda' requested but torch sees no CUDA device")
        g = _load(cigan, "cigan", CIGAN, device) if cigan else None
        inv = _load(inverse, "inverse", InverseModel, device)
        clf = _load(classifier, "classifier", TransitionClassifier, device) if classifier else None
        goal = (_load(goal_inverse, "goal_inverse", InverseModel, device) if goal_inverse
                else None)
        prov = {role: run_provenance(run) for role, run in
                (("cigan", cigan), ("inverse", inverse), ("classifier", classifier),
                 ("goal_inverse", goal_inverse)) if run}
        models = cls(cigan=g, inverse=inv, classifier=clf, provenance=prov, device=device,
                     goal_inverse=goal)
        models.check()
        return models

    @property
    def channels(self) -> int:
        """Image channels the models read."""
        return self.inverse.config.channels

    def check(self) -> None:
        """Raise ModelError when the models disagree on image channels."""
        chans = {"inverse": self.inverse.config.channels}
        if self.goal_inverse is not None:
            chans["goal_inverse"] = self.goal_inverse.config.channels
        if self.cigan is not None:
            chans["cigan"] = self.cigan.config.channels
        if self.classifier is not None:
            chans["classifier"] = self.classifier.config.channels
        if len(set(chans.values())) > 1:
            raise ModelError(f"the models read different image channels {chans}; use models "
                             "trained on one domain")

    @property
    def goal_tracker(self) -> InverseModel:
        """The inverse model that acts toward the real goal image (``goal_inverse`` or
        ``inverse``)."""
        return self.goal_inverse if self.goal_inverse is not None else self.inverse

    def check_domain(self, domain: str) -> None:
        """Raise ModelError when a model's run was trained on another domain than ``domain``
        (runs that record no domain pass)."""
        other = {role: p["domain"] for role, p in self.provenance.items()
                 if p.get("domain") and p["domain"] != domain}
        if other:
            raise ModelError(f"the {domain} tasks need models of {domain}; these were trained "
                             f"on {other}")

    @property
    def tracker_draws_both(self) -> bool:
        """The inverse model was trained on pairs whose two images the CIGAN drew
        (``--cigan-images both``): it should track from G's image of the observation
        (``ActConfig.reconstruct_observation``)."""
        return self.provenance.get("inverse", {}).get("cigan_images") == "both"

    def tracker_mismatch(self) -> str:
        """Why the inverse model's training images do not match this CIGAN's ("" if they
        do, or if it was trained on real images alone)."""
        trained_on = self.provenance.get("inverse", {}).get("cigan_checkpoint_sha256", "")
        path = self.provenance.get("cigan", {}).get("path", "")
        if not trained_on or not path:
            return ""
        from vpa.data.index import file_sha256
        from vpa.train.checkpoint import checkpoint_path

        if file_sha256(checkpoint_path(path)) == trained_on:
            return ""
        return (f"the inverse model {self.provenance['inverse']['path']} was trained on the "
                f"images of another CIGAN checkpoint than {path}'s; pass the CIGAN run it was "
                "trained with (its provenance.json names it)")

    def latent_graph(self, config: GraphConfig) -> LatentGraph:
        """The graph planner's encoded frames, built on first use and kept (one per config).

        The frames are ``config.dataset``'s, or else the CIGAN's training dataset, read from
        its run's provenance.

        Raises:
            ModelError: no CIGAN.
            PlanError: no dataset recorded or given.
            DatasetError: the dataset is missing or its index is stale.
        """
        cigan = self.require_cigan("the graph planner")
        key = config.key()
        if key not in self._graphs:
            prov = self.provenance.get("cigan", {})
            self._graphs[key] = graph_for_run(cigan, config, prov.get("dataset", ""),
                                              prov.get("path") or None)
        return self._graphs[key]

    def require_cigan(self, why: str) -> CIGAN:
        """The CIGAN, or ModelError saying why it is needed."""
        if self.cigan is None:
            raise ModelError(f"{why} needs a CIGAN run: pass --model CIGAN_RUN,INVERSE_RUN "
                             "(or --cigan RUN)")
        return self.cigan


def parse_model_arg(model: str | None, cigan: str | None = None, inverse: str | None = None,
                    classifier: str | None = None) -> tuple[str | None, str | None, str | None]:
    """(cigan, inverse, classifier) from ``--model A[,B[,C]]`` and/or the separate flags.

    ``--model`` lists runs in the order CIGAN, INVERSE, CLASSIFIER; a separate flag wins over
    the same position of ``--model``; empty entries are skipped (``--model ,INV``).
    """
    parts = [p.strip() for p in model.split(",")] if model else []
    if len(parts) > 3:
        raise ModelError(f"--model {model!r}: at most CIGAN,INVERSE,CLASSIFIER (3 runs)")
    parts += [""] * (3 - len(parts))
    return (cigan or parts[0] or None, inverse or parts[1] or None,
            classifier or parts[2] or None)
