"""``ExecutionLog``: one execution episode, written by the convention every reader expects.

    with ExecutionLog(out_dir, "t07-vpa", domain="block-wall", env_params=env.params(),
                      action_names=env.action_names, state_names=env.state_names,
                      image_shape=env.image_shape, method="vpa", extra={...}) as log:
        log.start(context=env.context(), goal_image=goal)
        log.observe(0, obs, state, distance=d)       # /observation/image, /state, 'distance'
        log.plan(0, result)                          # replan event, /plan/image|latent|score
        log.action(0, action)                        # /action (leads from step 0 to 1)
        log.observe(1, obs, state, distance=d)
        ...
        log.done(steps, success=True, final_distance=0.3, reason="success")

The convention (:mod:`vpa.replay`): ``replan`` events with increasing plan ids, the adopted
plan's waypoints on ``/plan/image`` + ``/plan/latent`` at the step it is made, ``/plan/score``
for every candidate, a ``distance`` event per step, ``/goal/image`` at step 0, and with
``reconstruct_observation`` the image the tracker was given on ``/tracker/image`` at each
step it tracked a waypoint. The episode
ends with a ``done`` event, detail ``{"success", "final_distance", "steps", "reason"}``
(reason ``success`` | ``goal`` (the plan ran out) | ``budget`` | ``no_plan``), from which the
evaluator computes its tables. Baselines without plans (inverse-only, batch RL) use the same
class and simply never call :meth:`plan`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from vpa.constants import STREAM_EXECUTION, TOPIC_CONTEXT, TOPIC_GOAL_IMAGE, TOPIC_TRACKER_IMAGE
from vpa.errors import LogWriteError
from vpa.log import EpisodeFacts, EpisodeWriter
from vpa.plan.plan_log import log_plan
from vpa.plan.planner import PlanResult

EVENT_RESET = "reset"
EVENT_DISTANCE = "distance"
EVENT_DONE = "done"
SOURCE_ACT = "act"
DONE_REASONS = ("success", "goal", "budget", "no_plan")


class ExecutionLog:
    """Writes one ``execution`` episode (a context manager around :class:`EpisodeWriter`).

    Args:
        folder: the output folder (created); the file is ``folder/<episode_id>.mcap``.
        episode_id: the episode id (file stem); refused if the file exists.
        domain: the domain.
        env_params: the scene (``env.params()``).
        action_names: ``/action`` columns (the env's ``action_names``).
        state_names: ``/state`` columns (the env's ``state_names``).
        image_shape: (H, W, C) of the observations.
        method: what acts (``vpa``, ``inverse-only``, ``batch-rl``...), kept in ``extra``.
        extra: more facts (task, config, models); ``method`` is added.
        seed: the run's seed.
        source: the episode's source (``act``).

    Raises:
        LogWriteError: the file exists, or a message is malformed.
    """

    def __init__(self, folder: str | Path, episode_id: str, *, domain: str,
                 env_params: Mapping[str, Any], action_names: Sequence[str],
                 state_names: Sequence[str], image_shape: Sequence[int], method: str,
                 extra: Mapping[str, Any] | None = None, seed: int = -1,
                 source: str = SOURCE_ACT) -> None:
        Path(folder).mkdir(parents=True, exist_ok=True)
        self.facts = EpisodeFacts(
            episode_id=episode_id, stream=STREAM_EXECUTION, domain=domain, source=source,
            spec_name=method, seed=seed, env_params=dict(env_params),
            action_names=tuple(action_names), state_names=tuple(state_names),
            image_shape=tuple(int(v) for v in image_shape),  # type: ignore[arg-type]
            extra={"method": method, **(extra or {})})
        self._writer = EpisodeWriter(folder, self.facts)
        self._next_plan_id = 0
        self.plans = 0
        self.last_step = 0
        self._done = False

    @property
    def path(self) -> Path:
        """The episode file (``.partial`` until finished)."""
        return self._writer.path

    def __enter__(self) -> ExecutionLog:
        self._writer.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._done:  # done() finished the episode
            return
        self._writer.abort()  # whatever was flushed stays a .partial for `vpa recover`
        if exc_type is None:
            raise LogWriteError(f"{self.path}: execution log closed without done(); the "
                                "episode stays a .partial")

    # --- the convention ----------------------------------------------------------------------
    def start(self, *, goal_image: np.ndarray, context: np.ndarray | None = None,
              detail: Mapping[str, Any] | None = None) -> None:
        """Step 0: the ``reset`` event, the context image (if any), the goal image."""
        self._writer.event(0, EVENT_RESET, dict(detail or {}))
        if context is not None:
            self._writer.image(0, context, TOPIC_CONTEXT)
        self._writer.image(0, goal_image, TOPIC_GOAL_IMAGE)

    def goal(self, step: int, image: np.ndarray) -> None:
        """A new goal image (when the goal changes during the episode)."""
        self._writer.image(step, image, TOPIC_GOAL_IMAGE)

    def observe(self, step: int, image: np.ndarray, state: np.ndarray | None = None, *,
                distance: float | None = None) -> None:
        """The observation at ``step``, its ground-truth state and distance to the goal."""
        self._writer.image(step, image)
        if state is not None:
            self._writer.state(step, state)
        if distance is not None:
            self._writer.event(step, EVENT_DISTANCE, {"distance": float(distance)})
        self.last_step = max(self.last_step, step)

    def action(self, step: int, action: np.ndarray | Sequence[float]) -> None:
        """The action taken at ``step`` (it leads to the observation of ``step + 1``)."""
        self._writer.action(step, action)

    def plan(self, step: int, result: PlanResult, detail: Mapping[str, Any] | None = None) -> int:
        """An adopted plan (and the candidates beside it); returns its plan id."""
        adopted = log_plan(self._writer, step, self._next_plan_id, result, detail)
        self._next_plan_id += len(result.candidates)
        self.plans += 1
        return adopted

    def tracker_view(self, step: int, image: np.ndarray) -> None:
        """The image the tracker was given for the observation at ``step`` (G's image of it,
        with ``reconstruct_observation``)."""
        self._writer.image(step, image, TOPIC_TRACKER_IMAGE)

    def event(self, step: int, kind: str, detail: Mapping[str, Any] | None = None) -> None:
        """Any other event (``no_plan``, ``note``...)."""
        self._writer.event(step, kind, dict(detail or {}))

    def done(self, step: int, *, success: bool, final_distance: float, steps: int,
             reason: str) -> Path:
        """The final ``done`` event; finishes the episode and returns its path.

        Raises:
            LogWriteError: an unknown reason or a non-finite distance.
        """
        if reason not in DONE_REASONS:
            raise LogWriteError(f"done reason {reason!r} is not one of {DONE_REASONS}")
        if not math.isfinite(final_distance):
            raise LogWriteError(f"final_distance must be finite, got {final_distance}")
        self._writer.event(step, EVENT_DONE, {"success": bool(success),
                                              "final_distance": float(final_distance),
                                              "steps": int(steps), "reason": reason})
        self._done = True
        return self._writer.finish()
