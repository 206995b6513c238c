"""The start and goal images of a plan: an image file or a frame of an episode.

A plan's start and goal come from an image file or from a frame of an episode:
``IMG`` (PNG/JPEG) or ``EPISODE[:STEP]`` (an ``.mcap``; STEP defaults to the first frame for
the start and the last for the goal). An episode frame also brings its ground-truth state (when
the episode logs one), its context image and its scene, so that ``vpa act --plan`` can put the
simulated object where the plan starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vpa.constants import EPISODE_SUFFIX
from vpa.errors import PlanError, VpaError


@dataclass
class ImageSource:
    """One start or goal image and what is known about it.

    Attributes:
        image: uint8 (64, 64, C).
        spec: where it came from, as given (``path`` or ``path:step``).
        path: the image file or episode.
        step: the episode frame's step (-1 for an image file).
        state: the ground-truth state at that step, when the episode logs one.
        context: the episode's context (obstacles-only) image, if any.
        domain: the episode's domain ("" for an image file).
        env_params: the episode's scene parameters ({} for an image file).
        reset_seed: the seed the episode's scene was reset with (-1 when unknown).
        state_names: the episode's state columns.
    """

    image: np.ndarray
    spec: str
    path: str
    step: int = -1
    state: np.ndarray | None = None
    context: np.ndarray | None = None
    domain: str = ""
    env_params: dict[str, Any] = field(default_factory=dict)
    reset_seed: int = -1
    state_names: tuple[str, ...] = ()

    def describe(self) -> dict[str, Any]:
        """JSON-able summary (for a plan's provenance)."""
        return {"spec": self.spec, "path": self.path, "step": self.step, "domain": self.domain,
                "state": None if self.state is None else self.state.tolist(),
                "reset_seed": self.reset_seed}


def load_image_source(spec: str, *, default_last: bool = False) -> ImageSource:
    """Read ``IMG`` or ``EPISODE[:STEP]``.

    Args:
        spec: an image file, an episode ``.mcap``, or ``episode.mcap:STEP``.
        default_last: without ``:STEP``, take the episode's last frame (goals) instead of its
            first (starts).

    Returns:
        The image and what the episode knows about it.

    Raises:
        PlanError: the file is missing, the step is not in the episode, or it does not decode.
    """
    path, step_text = spec, ""
    head, sep, tail = spec.rpartition(":")
    if sep and head.endswith(EPISODE_SUFFIX) and tail.lstrip("-").isdigit():
        path, step_text = head, tail
    p = Path(path)
    if not p.is_file():
        raise PlanError(f"{spec}: no such file; give an image (PNG/JPEG) or EPISODE.mcap[:STEP]")
    if p.name.endswith(EPISODE_SUFFIX):
        return _from_episode(p, spec, int(step_text) if step_text else None, default_last)
    from vpa.ingest.ros_images import read_image_file

    try:
        image = read_image_file(str(p))
    except VpaError as exc:
        raise PlanError(str(exc)) from exc
    if image.ndim == 2:
        image = image[:, :, None]
    return ImageSource(image=image, spec=spec, path=str(p))


def _from_episode(path: Path, spec: str, step: int | None, default_last: bool) -> ImageSource:
    from vpa.log import EpisodeReader

    try:
        ep = EpisodeReader(path)
        steps, frames = ep.frames()
    except VpaError as exc:
        raise PlanError(f"{spec}: {exc}") from exc
    if len(steps) == 0:
        raise PlanError(f"{spec}: the episode has no observation frames")
    if step is None:
        i = len(steps) - 1 if default_last else 0
    else:
        where = np.flatnonzero(steps == step)
        if len(where) == 0:
            raise PlanError(f"{spec}: no frame at step {step}; the episode has steps "
                            f"{int(steps[0])}..{int(steps[-1])}")
        i = int(where[0])
    s_steps, states = ep.states()
    state = None
    match = np.flatnonzero(s_steps == steps[i])
    if len(match):
        state = states[int(match[0])].copy()
    return ImageSource(image=frames[i], spec=spec, path=str(path), step=int(steps[i]),
                       state=state, context=ep.context(), domain=ep.facts.domain,
                       env_params=dict(ep.facts.env_params), reset_seed=int(ep.facts.seed),
                       state_names=tuple(ep.facts.state_names))
