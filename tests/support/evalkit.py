"""Helpers of the evaluation tests: synthetic execution episodes and tiny trained models.

:func:`write_execution` writes an execution episode the way the act loop does (through
:class:`vpa.act.execution_log.ExecutionLog`), with chosen distances, so a test knows every number a
report must compute. Rope plan images (for the plausibility checks) are written on the
convention's topics through the episode writer itself.

:func:`domain_kit` records a tiny labelled dataset of a domain and trains debug-preset models
on it, once per session (block-wall reuses the plan tests' kit).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from support.plan_kit import one_thread

REPO = Path(__file__).resolve().parents[2]

TEST_ACT: dict[str, Any] = {
    "max_steps": 3,
    "plan": {"waypoints": 2, "samples": 2, "encode": {"restarts": 1, "steps": 1},
             "astar": {"max_nodes": 3, "neighbours": 4, "max_seconds": 0.5,
                       "goal_radius": 1e3}}}
"""ActConfig fields that make a debug execution take a fraction of a second (a debug model's
latents have no scale to speak of: the huge goal radius makes every A* search end at once)."""


def task_dict(task_id: str, domain: str = "block-wall", suite: str = "") -> dict[str, Any]:
    """A task as facts.extra holds it (states are not used by the report)."""
    from vpa.act.task import Task

    n = {"two-block": 4, "block-wall": 2}.get(domain, 40)
    return Task(task_id, domain, {}, tuple([0.1] * n), tuple([0.2] * n),
                suite=suite or domain).to_dict()


def write_execution(folder: Path, task_id: str, *, domain: str = "block-wall", suite: str = "",
                    method: str = "vpa", select: str = "auto", planner: str = "interpolate",
                    distances: Sequence[float] = (1.0, 0.6, 0.3), success: bool | None = None,
                    done: bool = True, episode_id: str | None = None,
                    extra: dict[str, Any] | None = None) -> Path:
    """An execution episode whose per-step distances are ``distances`` (the last is final).

    ``success`` defaults to the final distance below the domain's radius (0.5 for the blocks,
    0.05 for the rope). Without ``done`` the episode is finished without a ``done`` event (a
    run cut short and recovered).
    """
    from vpa.act.execution_log import ExecutionLog
    from vpa.log import EpisodeFacts, EpisodeWriter

    radius = 0.05 if domain.startswith("rope") else 0.5
    c = 1 if domain.startswith("rope") else 3
    eid = episode_id or f"{task_id}-{method.replace(':', '-').replace(',', '-')}-{select}"
    act_config = {"method": method, "select": select, "planner": planner}
    facts_extra = {"task": task_dict(task_id, domain, suite), "act_config": act_config,
                   "models": {}, **(extra or {})}
    image = np.zeros((64, 64, c), np.uint8)
    final = float(distances[-1])
    if not done:
        facts = EpisodeFacts(episode_id=eid, stream="execution", domain=domain, source="act",
                             image_shape=(64, 64, c), extra={"method": method, **facts_extra})
        with EpisodeWriter(folder, facts) as w:
            for t, d in enumerate(distances):
                w.image(t, image)
                w.event(t, "distance", {"distance": float(d)})
        return folder / f"{eid}.mcap"
    with ExecutionLog(folder, eid, domain=domain, env_params={}, action_names=("dx_m", "dy_m"),
                      state_names=(), image_shape=(64, 64, c), method=method,
                      extra=facts_extra) as log:
        log.start(goal_image=image)
        for t, d in enumerate(distances):
            log.observe(t, image, distance=float(d))
            if t < len(distances) - 1:
                log.action(t, [0.01, 0.0])
        return log.done(len(distances) - 1,
                        success=final < radius if success is None else success,
                        final_distance=final, steps=len(distances) - 1,
                        reason="success" if final < radius else "budget")


def rope_image(points: Sequence[tuple[int, int]], obstacles: bool = True,
               thickness: int = 2) -> np.ndarray:
    """A one-channel 64×64 rope image: a polyline of rope pixels (255) over obstacles (128)."""
    import cv2

    img = np.zeros((64, 64), np.uint8)
    if obstacles:
        img[10:20, 28:38] = 128
        img[44:54, 28:38] = 128
    cv2.polylines(img, [np.array(points, np.int32)], False, 255, thickness)
    return img[:, :, None]


def rope_context() -> np.ndarray:
    """The obstacles of :func:`rope_image` alone."""
    return _obstacles()


def _obstacles() -> np.ndarray:
    img = np.zeros((64, 64), np.uint8)
    img[10:20, 28:38] = 128
    img[44:54, 28:38] = 128
    return img[:, :, None]


def write_rope_execution(folder: Path, task_id: str, plan: Sequence[np.ndarray],
                         start: np.ndarray, *, success: bool, final: float,
                         domain: str = "rope-moving") -> Path:
    """A rope execution with a first plan of the given waypoint images (convention topics)."""
    from vpa.constants import TOPIC_CONTEXT, TOPIC_GOAL_IMAGE, TOPIC_PLAN_IMAGE
    from vpa.log import EpisodeFacts, EpisodeWriter

    extra = {"method": "vpa", "task": task_dict(task_id, domain),
             "act_config": {"method": "vpa", "select": "auto", "planner": "astar"},
             "models": {}}
    facts = EpisodeFacts(episode_id=f"{task_id}-vpa", stream="execution", domain=domain,
                         source="act", image_shape=(64, 64, 1), extra=extra)
    with EpisodeWriter(folder, facts) as w:
        w.event(0, "reset", {})
        w.image(0, _obstacles(), TOPIC_CONTEXT)
        w.image(0, plan[-1], TOPIC_GOAL_IMAGE)
        w.image(0, start)
        w.event(0, "distance", {"distance": 0.3})
        w.event(0, "replan", {"plan": 0})
        for i, img in enumerate(plan):
            w.image(0, img, TOPIC_PLAN_IMAGE)
            w.plan_latent(0, 0, i, np.zeros(4, np.float32))
        w.image(1, start)
        w.event(1, "distance", {"distance": final})
        w.event(1, "done", {"success": success, "final_distance": final, "steps": 1,
                            "reason": "goal"})
    return folder / f"{task_id}-vpa.mcap"


@dataclass(frozen=True)
class DomainKit:
    """A tiny labelled dataset of a domain and debug-preset runs trained on it."""

    domain: str
    dataset: Path
    cigan: Path
    inverse: Path
    classifier: Path
    vae: Path | None = None


def domain_kit(base: Path, domain: str, *, vae: bool = False) -> DomainKit:
    """Record 6 labelled episodes of 8 steps and train debug models (once per session)."""
    if domain == "block-wall" and not vae:
        from support.plan_kit import trained_models

        k = trained_models(base)
        return DomainKit(domain, k.dataset, k.cigan, k.inverse, k.classifier)
    from vpa.record.recorder import record
    from vpa.record.spec import load_spec
    from vpa.train import resolve, train

    root = base / f"eval-kit-{domain}"
    kit = DomainKit(domain, root / "data", root / "cigan", root / "inverse",
                    root / "classifier", root / "vae" if vae else None)
    marker = root / ("done-vae" if vae else "done")
    if marker.is_file():
        return kit
    root.mkdir(parents=True, exist_ok=True)
    if not (root / "recorded").is_file():
        spec = load_spec(REPO / f"recorders/{domain}-random-poke.toml").with_overrides(episodes=6)
        record(dataclasses.replace(spec, steps_per_episode=8), kit.dataset, progress=False)
        (root / "recorded").write_text("ok\n")
    runs = [("cigan", kit.cigan), ("inverse", kit.inverse), ("classifier", kit.classifier)]
    if kit.vae is not None:
        runs.append(("vae", kit.vae))
    with one_thread():
        for name, out in runs:
            if not (out / "checkpoints" / "last.pt").is_file():
                train(resolve(name, str(kit.dataset), str(out), preset="debug", epochs=1,
                              max_steps_per_epoch=1), progress=False)
    marker.write_text("ok\n")
    return kit
