"""Image preprocessing, as in the paper's preprocessing figure: the camera photo, the background
removed, one colour channel, small.

    pre = Preprocess.from_dict({"steps": [
        {"op": "crop", "x": 80, "y": 0, "width": 480, "height": 480},
        {"op": "remove_background", "frame": "empty_table.png", "threshold": 25},
        {"op": "grayscale"},
    ]}, where="rope.toml [preprocess]", base_dir=Path("recorders"))
    small = pre(photo)                  # uint8 (480, 640, 3) RGB → uint8 (64, 64, 1)

The public API is :class:`Preprocess` (``from_dict``, ``__call__``, ``to_dict``,
``fingerprint``, ``out_shape``) and the step registry :data:`STEPS` / :func:`make_step`;
recorders and converters share it, so a spec's ``[preprocess]`` table means the same
everywhere. Steps run in order on uint8 (H, W, C) images, RGB or mono (C = 1); after the last
step the image is resized to ``size`` × ``size`` (64) unless it already has that size.

Steps (``op`` and its parameters):

- ``crop``: ``x``, ``y``, ``width``, ``height`` (pixels; the box must fit the image).
- ``remove_background``: pixels that look like the background become ``fill`` (default 0).
  Either ``frame`` (an image file of the empty scene, as the camera sees it; the steps before
  this one are applied to it too; a path relative to the spec) with ``threshold`` (a pixel is
  background when every channel differs from the frame by at most this much; default 30), or
  ``color`` (one value per channel) with ``threshold`` (every channel within this much of the
  colour).
- ``grayscale``: RGB → one channel (luma).
- ``channel``: keep one channel, ``index`` (0 = red).
- ``resize``: ``size`` (square) or ``width`` and ``height``; ``interpolation`` one of
  ``area`` (default: 2×2 box averages while the image is at least twice the target, then a
  bilinear step of less than 2×, or OpenCV's area resize when enlarging), ``linear``,
  ``nearest``, ``cubic``.
"""

from __future__ import annotations

import hashlib
import json
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np

from vpa.errors import ConvertError, SpecError
from vpa.ingest.ros_images import read_image_file

DEFAULT_SIZE = 64

_INTERPOLATION = {"area": cv2.INTER_AREA, "linear": cv2.INTER_LINEAR,
                  "nearest": cv2.INTER_NEAREST, "cubic": cv2.INTER_CUBIC}


@dataclass(frozen=True)
class StepContext:
    """What a step needs to build itself.

    Attributes:
        where: where the step's table is, for error messages (``file [preprocess].steps[2]``).
        base_dir: folder that relative file paths are relative to (the spec's folder).
        before: applies the steps before this one (a background frame goes through them).
    """

    where: str
    base_dir: Path | None
    before: Callable[[np.ndarray], np.ndarray]


class Step(ABC):
    """One preprocessing step: a pure function uint8 (H, W, C) → uint8 (H', W', C')."""

    OP: ClassVar[str]
    KEYS: ClassVar[tuple[str, ...]]  # parameters besides ``op``

    @classmethod
    @abstractmethod
    def from_params(cls, params: Mapping[str, Any], ctx: StepContext) -> Step:
        """Build the step from its table (``op`` already checked)."""

    @abstractmethod
    def __call__(self, img: np.ndarray) -> np.ndarray:
        """Apply the step."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """The step's table (with ``op``), canonical: from_params(to_dict()) is equal."""

    def files(self) -> list[Path]:
        """Files the step reads (their content is part of the pipeline's fingerprint)."""
        return []


def _get(params: Mapping[str, Any], key: str, kind: type | tuple[type, ...], where: str,
         default: Any = ..., *, minimum: float | None = None) -> Any:
    if key not in params:
        if default is ...:
            raise SpecError(f"{where}: {params.get('op', 'step')!r} needs {key!r}")
        return default
    value: Any = params[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if (isinstance(value, bool) and bool not in kinds) or not isinstance(value, kinds):
        names = " or ".join(k.__name__ for k in kinds)
        raise SpecError(f"{where}: {key} = {value!r} must be {names}")
    if minimum is not None and params[key] < minimum:
        raise SpecError(f"{where}: {key} = {value!r} must be >= {minimum}")
    return value


def _channels(value: Any, key: str, where: str) -> tuple[int, ...]:
    vals = (value,) if isinstance(value, int) and not isinstance(value, bool) else value
    if (not isinstance(vals, (list, tuple)) or len(vals) not in (1, 3)
            or not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255
                       for v in vals)):
        raise SpecError(f"{where}: {key} = {value!r} must be an int 0..255 or a list of 1 or "
                        "3 of them")
    return tuple(vals)


@dataclass(frozen=True)
class Crop(Step):
    """Keep the box ``x, y, width, height``."""

    x: int
    y: int
    width: int
    height: int
    OP: ClassVar[str] = "crop"
    KEYS: ClassVar[tuple[str, ...]] = ("x", "y", "width", "height")

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: StepContext) -> Crop:
        return cls(_get(params, "x", int, ctx.where, minimum=0),
                   _get(params, "y", int, ctx.where, minimum=0),
                   _get(params, "width", int, ctx.where, minimum=1),
                   _get(params, "height", int, ctx.where, minimum=1))

    def __call__(self, img: np.ndarray) -> np.ndarray:
        h, w = img.shape[:2]
        if self.x + self.width > w or self.y + self.height > h:
            raise ConvertError(f"crop x={self.x} y={self.y} {self.width}x{self.height} does "
                               f"not fit a {w}x{h} image; fix [preprocess] crop")
        return img[self.y : self.y + self.height, self.x : self.x + self.width]

    def to_dict(self) -> dict[str, Any]:
        return {"op": self.OP, "x": self.x, "y": self.y, "width": self.width,
                "height": self.height}


@dataclass(frozen=True)
class RemoveBackground(Step):
    """Set background pixels (like a background frame, or like a colour) to ``fill``."""

    threshold: int
    fill: tuple[int, ...]
    frame_path: str = ""
    color: tuple[int, ...] = ()
    base_dir: Path | None = None
    background: np.ndarray | None = field(default=None, compare=False, repr=False)
    OP: ClassVar[str] = "remove_background"
    KEYS: ClassVar[tuple[str, ...]] = ("frame", "color", "threshold", "fill")

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: StepContext) -> RemoveBackground:
        has_frame, has_color = "frame" in params, "color" in params
        if has_frame == has_color:
            raise SpecError(f"{ctx.where}: remove_background needs exactly one of 'frame' (an "
                            "image file of the empty scene) or 'color'")
        threshold = _get(params, "threshold", int, ctx.where, 30, minimum=0)
        fill = _channels(params.get("fill", 0), "fill", ctx.where)
        if has_color:
            return cls(threshold, fill, color=_channels(params["color"], "color", ctx.where))
        frame = _get(params, "frame", str, ctx.where)
        path = Path(frame) if ctx.base_dir is None else ctx.base_dir / frame
        try:
            raw = read_image_file(str(path))
        except ConvertError as exc:
            raise SpecError(f"{ctx.where}: frame = {frame!r}: {exc}") from exc
        try:
            background = np.ascontiguousarray(ctx.before(raw))
        except ConvertError as exc:
            raise SpecError(f"{ctx.where}: the background frame {frame!r} does not go through "
                            f"the steps before remove_background: {exc}") from exc
        return cls(threshold, fill, frame_path=frame, base_dir=ctx.base_dir,
                   background=background)

    def __call__(self, img: np.ndarray) -> np.ndarray:
        c = img.shape[2]
        if self.background is not None:
            if img.shape != self.background.shape:
                raise ConvertError(
                    f"remove_background: the image is {img.shape[1]}x{img.shape[0]}x{c} here, "
                    f"the background frame {self.frame_path!r} is "
                    f"{self.background.shape[1]}x{self.background.shape[0]}x"
                    f"{self.background.shape[2]}; take the frame with the same camera")
            diff = cv2.absdiff(np.ascontiguousarray(img), self.background)
            mask = cv2.inRange(diff.reshape(diff.shape[0], diff.shape[1], -1),
                               (0,) * c, (self.threshold,) * c)
        else:
            color = self._per_channel(self.color, c, "color")
            lo = tuple(max(0, v - self.threshold) for v in color)
            hi = tuple(min(255, v + self.threshold) for v in color)
            mask = cv2.inRange(np.ascontiguousarray(img), lo, hi)
        out = img.copy()
        out[mask.astype(bool)] = self._per_channel(self.fill, c, "fill")
        return out

    @staticmethod
    def _per_channel(vals: tuple[int, ...], c: int, key: str) -> tuple[int, ...]:
        if len(vals) == 1:
            return vals * c
        if len(vals) != c:
            raise ConvertError(f"remove_background: {key} has {len(vals)} values but the "
                               f"image has {c} channel(s) at this step; give {c} value(s)")
        return vals

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"op": self.OP}
        if self.frame_path:
            out["frame"] = self.frame_path
        else:
            out["color"] = list(self.color)
        out["threshold"] = self.threshold
        out["fill"] = list(self.fill)
        return out

    def files(self) -> list[Path]:
        if not self.frame_path:
            return []
        return [Path(self.frame_path) if self.base_dir is None else
                self.base_dir / self.frame_path]


@dataclass(frozen=True)
class Grayscale(Step):
    """RGB (or RGBA) → one channel (luma); one channel stays as it is."""

    OP: ClassVar[str] = "grayscale"
    KEYS: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: StepContext) -> Grayscale:
        return cls()

    def __call__(self, img: np.ndarray) -> np.ndarray:
        c = img.shape[2]
        if c == 1:
            return img
        code = cv2.COLOR_RGB2GRAY if c == 3 else cv2.COLOR_RGBA2GRAY
        return cv2.cvtColor(np.ascontiguousarray(img), code)[:, :, None]

    def to_dict(self) -> dict[str, Any]:
        return {"op": self.OP}


@dataclass(frozen=True)
class Channel(Step):
    """Keep channel ``index`` only."""

    index: int
    OP: ClassVar[str] = "channel"
    KEYS: ClassVar[tuple[str, ...]] = ("index",)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: StepContext) -> Channel:
        return cls(_get(params, "index", int, ctx.where, minimum=0))

    def __call__(self, img: np.ndarray) -> np.ndarray:
        if self.index >= img.shape[2]:
            raise ConvertError(f"channel index {self.index} but the image has "
                               f"{img.shape[2]} channel(s) at this step")
        return img[:, :, self.index : self.index + 1]

    def to_dict(self) -> dict[str, Any]:
        return {"op": self.OP, "index": self.index}


@dataclass(frozen=True)
class Resize(Step):
    """Resize to ``width`` × ``height``."""

    width: int
    height: int
    interpolation: str = "area"
    OP: ClassVar[str] = "resize"
    KEYS: ClassVar[tuple[str, ...]] = ("size", "width", "height", "interpolation")

    @classmethod
    def from_params(cls, params: Mapping[str, Any], ctx: StepContext) -> Resize:
        interp = _get(params, "interpolation", str, ctx.where, "area")
        if interp not in _INTERPOLATION:
            raise SpecError(f"{ctx.where}: interpolation = {interp!r}; allowed: "
                            f"{', '.join(_INTERPOLATION)}")
        if "size" in params:
            if "width" in params or "height" in params:
                raise SpecError(f"{ctx.where}: resize takes 'size' or 'width'+'height', "
                                "not both")
            size = _get(params, "size", int, ctx.where, minimum=1)
            return cls(size, size, interp)
        return cls(_get(params, "width", int, ctx.where, minimum=1),
                   _get(params, "height", int, ctx.where, minimum=1), interp)

    def __call__(self, img: np.ndarray) -> np.ndarray:
        if img.shape[0] == self.height and img.shape[1] == self.width:
            return img
        interp = _INTERPOLATION[self.interpolation]
        if self.interpolation == "area":
            img = _halve(img, self.width, self.height)
            if img.shape[0] > self.height and img.shape[1] > self.width:
                # less than 2x left: bilinear reads every source pixel here, and OpenCV's
                # non-integer area resize is 10x slower (120x120 -> 64x64: ~120 us vs ~12 us)
                interp = cv2.INTER_LINEAR
        out = cv2.resize(np.ascontiguousarray(img), (self.width, self.height),
                         interpolation=interp)
        return out.reshape(self.height, self.width, -1)

    def to_dict(self) -> dict[str, Any]:
        if self.width == self.height:
            return {"op": self.OP, "size": self.width, "interpolation": self.interpolation}
        return {"op": self.OP, "width": self.width, "height": self.height,
                "interpolation": self.interpolation}


def _halve(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """Box-average by 2 along each axis while it is at least twice its target size.

    OpenCV's exact-integer area path is many times faster than one large non-integer area
    resize (480×480 → 64×64: ~0.15 ms instead of ~1.3 ms, with the bilinear last step); the
    result differs from OpenCV's area resize by one or two grey levels on average.
    """
    while True:
        fx = 2 if img.shape[1] >= 2 * width else 1
        fy = 2 if img.shape[0] >= 2 * height else 1
        if fx == fy == 1:
            return img
        h, w = img.shape[0] // fy, img.shape[1] // fx
        img = cv2.resize(img[: fy * h, : fx * w], (w, h), interpolation=cv2.INTER_AREA)
        img = img.reshape(h, w, -1)


STEPS: dict[str, type[Step]] = {c.OP: c for c in (Crop, RemoveBackground, Grayscale,
                                                   Channel, Resize)}
"""The registry of steps by ``op``."""


def make_step(params: Mapping[str, Any], ctx: StepContext) -> Step:
    """Build one step from its table, checking ``op`` and every key.

    Raises:
        SpecError: unknown ``op`` or key, or a bad value.
    """
    if not isinstance(params, Mapping):
        raise SpecError(f"{ctx.where}: a step must be a table like {{op = \"crop\", ...}}, "
                        f"got {params!r}")
    op = params.get("op")
    cls = STEPS.get(op) if isinstance(op, str) else None
    if cls is None:
        raise SpecError(f"{ctx.where}: op = {op!r}; allowed: {', '.join(STEPS)}")
    unknown = sorted(set(params) - {"op", *cls.KEYS})
    if unknown:
        allowed = ", ".join(("op", *cls.KEYS))
        raise SpecError(f"{ctx.where}: unknown key(s) {', '.join(unknown)} for {op}; "
                        f"allowed: {allowed}")
    return cls.from_params(params, ctx)


def _as_uint8_hwc(img: np.ndarray) -> np.ndarray:
    if not isinstance(img, np.ndarray) or img.dtype != np.uint8:
        raise ConvertError(f"preprocess needs a uint8 numpy image, got "
                           f"{type(img).__name__} {getattr(img, 'dtype', '')}")
    if img.ndim == 2:
        return img[:, :, None]
    if img.ndim != 3 or img.shape[2] not in (1, 3, 4):
        raise ConvertError(f"preprocess needs an (H, W, C) image with C in 1, 3, 4; got "
                           f"shape {img.shape}")
    return img


class Preprocess:
    """A preprocessing pipeline: steps in order, then a resize to ``size`` × ``size``.

    Args:
        steps: the steps (see :data:`STEPS`).
        size: side of the output image (64 in this project).
    """

    KEYS = ("steps", "size")

    def __init__(self, steps: Sequence[Step] = (), size: int = DEFAULT_SIZE) -> None:
        self.steps: tuple[Step, ...] = tuple(steps)
        self.size = size
        self._final = Resize(size, size)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, *, where: str = "[preprocess]",
                  base_dir: str | Path | None = None) -> Preprocess:
        """Build a pipeline from a ``[preprocess]`` table: ``steps`` (a list of tables) and
        ``size`` (default 64).

        Args:
            d: the table (None or empty: only the resize).
            where: where the table is, for error messages (file name and table).
            base_dir: folder that relative file paths (background frames) are relative to.

        Raises:
            SpecError: an unknown key or step, a bad value, an unreadable background frame.
        """
        d = {} if d is None else d
        if not isinstance(d, Mapping):
            raise SpecError(f"{where}: must be a table with keys {', '.join(cls.KEYS)}")
        unknown = sorted(set(d) - set(cls.KEYS))
        if unknown:
            raise SpecError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: "
                            f"{', '.join(cls.KEYS)}")
        size = _get(d, "size", int, where, DEFAULT_SIZE, minimum=1)
        raw_steps = d.get("steps", [])
        if not isinstance(raw_steps, list):
            raise SpecError(f"{where}: steps must be a list of tables, got {raw_steps!r}")
        base = None if base_dir is None else Path(base_dir)
        steps: list[Step] = []
        for i, params in enumerate(raw_steps):
            ctx = StepContext(f"{where}.steps[{i}]", base, _Prefix(tuple(steps)))
            steps.append(make_step(params, ctx))
        return cls(steps, size)

    def __call__(self, img: np.ndarray) -> np.ndarray:
        """Preprocess one image.

        Args:
            img: uint8 (H, W, C), RGB (C = 3), RGBA (4) or mono (1); (H, W) is taken as mono.

        Returns:
            uint8 (size, size, C'), C-contiguous; C' = 1 after ``grayscale``/``channel``.

        Raises:
            ConvertError: the image does not fit a step (crop box, background frame size,
                channel count).
        """
        out = self._final(_run(self.steps, _as_uint8_hwc(img)))
        if out.shape[2] == 4:  # RGBA input with no channel step: drop alpha
            out = out[:, :, :3]
        return np.ascontiguousarray(out)

    def reduced(self, width: int, height: int) -> tuple[int, Preprocess]:
        """The coarsest scale at which a ``width`` × ``height`` image may enter this pipeline.

        The final area resize box-averages 2×2 while the image is at least twice the target;
        a JPEG decoder can do the first of those halvings itself (its scaled IDCT). Returns
        ``(f, pipeline)``: ``f`` in 1, 2, 4, 8, and the pipeline that makes (to within a grey
        level or two) the same frame from the image at 1/``f`` of its size: the crops scaled
        by ``f``. ``f`` is 1 unless every step is a crop (its box on multiples of ``f``),
        ``grayscale`` or ``channel``, and the final resize would halve both sides at least
        ``log2 f`` times anyway.
        """
        w, h = width, height
        for step in self.steps:
            if isinstance(step, Crop):
                if step.x + step.width > w or step.y + step.height > h:
                    return 1, self  # the full-size pass names the problem
                w, h = step.width, step.height
            elif not isinstance(step, (Grayscale, Channel)):
                return 1, self
        f = 1
        while f < 8 and w // f >= 2 * self.size and h // f >= 2 * self.size:
            f *= 2

        def aligned(f: int) -> bool:
            boxes = [(s.x, s.y, s.width, s.height) for s in self.steps if isinstance(s, Crop)]
            return all(v % f == 0 for v in (width, height, *(v for b in boxes for v in b)))

        while f > 1 and not aligned(f):
            f //= 2
        if f == 1:
            return 1, self
        steps = [Crop(s.x // f, s.y // f, s.width // f, s.height // f) if isinstance(s, Crop)
                 else s for s in self.steps]
        return f, Preprocess(steps, self.size)

    def out_shape(self, in_shape: tuple[int, ...]) -> tuple[int, int, int]:
        """The output shape for an input of ``in_shape`` (runs the pipeline on zeros)."""
        out = self(np.zeros(in_shape, dtype=np.uint8))
        return (int(out.shape[0]), int(out.shape[1]), int(out.shape[2]))

    def to_dict(self) -> dict[str, Any]:
        """The canonical ``[preprocess]`` table."""
        return {"size": self.size, "steps": [s.to_dict() for s in self.steps]}

    def files(self) -> list[Path]:
        """Files the pipeline reads (background frames)."""
        return [p for s in self.steps for p in s.files()]

    @property
    def fingerprint(self) -> str:
        """sha256 of the canonical table and the content of every file it reads."""
        h = hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode())
        for p in self.files():
            h.update(b"\0" + hashlib.sha256(p.read_bytes()).digest())
        return h.hexdigest()

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Preprocess) and self.fingerprint == other.fingerprint

    def __hash__(self) -> int:
        return hash(self.fingerprint)

    def __repr__(self) -> str:
        return f"Preprocess({self.to_dict()!r})"


@dataclass(frozen=True)
class _Prefix:
    """The steps before one step, as a function (for background frames)."""

    steps: tuple[Step, ...]

    def __call__(self, img: np.ndarray) -> np.ndarray:
        return _run(self.steps, _as_uint8_hwc(img))


def _run(steps: Sequence[Step], img: np.ndarray) -> np.ndarray:
    for step in steps:
        img = step(img)
    return img
