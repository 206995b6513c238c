"""Top-down 64×64 rendering shared by every domain, and the one-channel preprocessing.

Two renderers draw the same scene and agree pixel for pixel away from edge ties:

- ``"pybullet"``: ``getCameraImage`` with ``ER_TINY_RENDERER`` from a camera 100 m above the
  table with a narrow frustum (orthographic-ish: a 5 cm tall block is magnified by 0.05 %),
  ambient light only, no shadows, so every surface keeps its flat colour.
- ``"numpy"``: the scene drawn from the state with numpy, sampling each pixel at the same
  point the tiny renderer samples (pixel corners, edges inclusive), so it reproduces the
  pybullet image without a rasteriser.

Why numpy (figures in docs/findings.md; ``observe()`` repeated 2,000 times, one process on a
2-core CPU): two-block 0.04 ms per frame with numpy, 0.78 ms with pybullet; block-wall
0.05 / 1.04 ms; rope 0.8 / 1.7 ms (both including the one-channel preprocessing). A full
two-block transition (``sample_action`` + ``step`` with its observation) runs at ~9,000/s
with numpy and ~830/s with pybullet. The numpy renderer is the default everywhere: for the
blocks it is 15-20x faster, which leaves the recorder (≥ 350 transitions/s with PNG and MCAP)
its budget, and its images are the pybullet images except for pixels whose sample point lies
exactly on an edge (``tests/sim/test_render.py`` pins < 1 % disagreement; measured 0-0.3 %);
for the rope it is 2x faster and the rope step is dominated by physics anyway. The rope's
physics is pybullet either way; pass ``renderer="pybullet"`` to any domain to render with it.

Preprocessing (paper, Fig. "Preprocessing"): the RGB rendering has its background removed and
is mapped to one channel, the movable object white and obstacles one grey level, by
classifying each pixel to the nearest colour of a small palette (:func:`to_one_channel`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from vpa.errors import SimError
from vpa.sim._bullet import p

IMAGE_SIZE_PX = 64
"""Side of every observation image, in pixels."""

RENDERERS = ("numpy", "pybullet")
"""Names accepted by every domain's ``renderer`` parameter."""

Rgb = tuple[int, int, int]
FloatArray = npt.NDArray[np.float64]
ImageArray = npt.NDArray[np.uint8]

_CAMERA_HEIGHT_M = 100.0
_CAMERA_DEPTH_M = 5.0


@dataclass(frozen=True)
class TopDownCamera:
    """A camera looking straight down at a square of the table centred at the origin.

    World x grows to the right of the image, world y towards its top. Pixel column ``c``
    samples ``x = -h + c * 2h / size`` and row ``r`` samples ``y = -h + (size - 1 - r) * 2h /
    size`` (``h`` the half extent), the sample points of pybullet's tiny renderer.

    Attributes:
        half_extent_m: Half the side of the square seen by the camera, in metres.
        size_px: Image side in pixels.
    """

    half_extent_m: float
    size_px: int = IMAGE_SIZE_PX

    @property
    def metres_per_px(self) -> float:
        """Side of one pixel on the table, in metres."""
        return 2.0 * self.half_extent_m / self.size_px

    @property
    def sample_x_m(self) -> FloatArray:
        """World x sampled by each image column, shape ``(size_px,)``."""
        return -self.half_extent_m + np.arange(self.size_px, dtype=np.float64) * self.metres_per_px

    @property
    def sample_y_m(self) -> FloatArray:
        """World y sampled by each image row (top row first), shape ``(size_px,)``."""
        rows = np.arange(self.size_px, dtype=np.float64)
        return -self.half_extent_m + (self.size_px - 1 - rows) * self.metres_per_px

    def world_to_pixel(self, xy: npt.ArrayLike) -> FloatArray:
        """Continuous ``(column, row)`` image coordinates of world points.

        Args:
            xy: World points, shape ``(..., 2)``, in metres.

        Returns:
            ``(..., 2)`` float array; integer values fall on sample points.
        """
        pts = np.asarray(xy, dtype=np.float64)
        col = (pts[..., 0] + self.half_extent_m) / self.metres_per_px
        row = self.size_px - 1 - (pts[..., 1] + self.half_extent_m) / self.metres_per_px
        return np.stack([col, row], axis=-1)

    def view_matrix(self) -> list[float]:
        """pybullet view matrix of this camera."""
        return list(
            p.computeViewMatrix(
                cameraEyePosition=[0.0, 0.0, _CAMERA_HEIGHT_M],
                cameraTargetPosition=[0.0, 0.0, 0.0],
                cameraUpVector=[0.0, 1.0, 0.0],
            )
        )

    def projection_matrix(self) -> list[float]:
        """pybullet projection matrix: a frustum that sees exactly the square at z = 0."""
        near = _CAMERA_HEIGHT_M - _CAMERA_DEPTH_M
        far = _CAMERA_HEIGHT_M + _CAMERA_DEPTH_M
        side = self.half_extent_m * near / _CAMERA_HEIGHT_M
        return list(p.computeProjectionMatrix(-side, side, -side, side, near, far))


def pybullet_rgba(color: Rgb) -> list[float]:
    """A colour as pybullet's rgba floats, chosen so the tiny renderer gives back ``color``.

    The tiny renderer truncates ``255 * c``; the half-step keeps float error from giving
    ``c - 1``.
    """
    return [(channel + 0.5) / 255.0 for channel in color] + [1.0]


def blank(camera: TopDownCamera, color: Rgb) -> ImageArray:
    """A ``(size, size, 3)`` image filled with one colour."""
    image = np.empty((camera.size_px, camera.size_px, 3), dtype=np.uint8)
    image[...] = color
    return image


def fill_box(
    image: ImageArray,
    camera: TopDownCamera,
    center_xy: Sequence[float] | FloatArray,
    half_size_xy: Sequence[float] | FloatArray,
    color: Rgb | int,
) -> None:
    """Paint an axis-aligned rectangle (edges inclusive) into ``image`` in place.

    Args:
        image: ``(H, W, C)`` uint8 image to paint on.
        camera: The camera that produced ``image``.
        center_xy: Rectangle centre, metres.
        half_size_xy: Half side lengths along x and y, metres.
        color: RGB triple, or one level for a one-channel image.
    """
    xs = camera.sample_x_m
    ys = camera.sample_y_m
    cols = np.nonzero(np.abs(xs - center_xy[0]) <= half_size_xy[0])[0]
    rows = np.nonzero(np.abs(ys - center_xy[1]) <= half_size_xy[1])[0]
    if cols.size and rows.size:
        image[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1] = color


def fill_stroke(
    image: ImageArray,
    camera: TopDownCamera,
    points_xy: FloatArray,
    radius_m: float,
    color: Rgb | int,
) -> None:
    """Paint a thick polyline with round ends and joints (a chain of capsules) in place.

    A pixel is painted when its sample point lies within ``radius_m`` of any segment.

    Args:
        image: ``(H, W, C)`` uint8 image to paint on.
        camera: The camera that produced ``image``.
        points_xy: Polyline vertices, ``(K, 2)`` metres, ``K >= 2``.
        radius_m: Half the stroke width, metres.
        color: RGB triple, or one level for a one-channel image.
    """
    pts = np.asarray(points_xy, dtype=np.float64)
    xs = camera.sample_x_m
    ys = camera.sample_y_m
    lo = pts.min(axis=0) - radius_m
    hi = pts.max(axis=0) + radius_m
    cols = np.nonzero((xs >= lo[0]) & (xs <= hi[0]))[0]
    rows = np.nonzero((ys >= lo[1]) & (ys <= hi[1]))[0]
    if not cols.size or not rows.size:
        return
    c0, c1, r0, r1 = cols[0], cols[-1] + 1, rows[0], rows[-1] + 1
    gx, gy = np.meshgrid(xs[c0:c1], ys[r0:r1])  # (h, w) each
    sample = np.stack([gx.ravel(), gy.ravel()], axis=1)  # (h*w, 2)
    start = pts[:-1]  # (S, 2)
    seg = pts[1:] - start  # (S, 2)
    seg_len2 = np.maximum(np.einsum("sd,sd->s", seg, seg), 1e-18)
    rel = sample[:, None, :] - start[None, :, :]  # (h*w, S, 2)
    t = np.clip(np.einsum("psd,sd->ps", rel, seg) / seg_len2, 0.0, 1.0)  # (h*w, S)
    nearest = rel - t[:, :, None] * seg[None, :, :]  # (h*w, S, 2)
    dist2 = np.einsum("psd,psd->ps", nearest, nearest).min(axis=1)  # (h*w,)
    mask = (dist2 <= radius_m * radius_m).reshape(gx.shape)
    image[r0:r1, c0:c1][mask] = color


def render_pybullet(client: int, camera: TopDownCamera) -> ImageArray:
    """Render the scene of a pybullet client with the tiny renderer.

    Args:
        client: pybullet physics client id.
        camera: The camera to render from.

    Returns:
        ``(size, size, 3)`` uint8 RGB image.
    """
    size = camera.size_px
    result: Any = p.getCameraImage(
        size,
        size,
        viewMatrix=camera.view_matrix(),
        projectionMatrix=camera.projection_matrix(),
        renderer=p.ER_TINY_RENDERER,
        flags=p.ER_NO_SEGMENTATION_MASK,
        shadow=0,
        lightAmbientCoeff=1.0,
        lightDiffuseCoeff=0.0,
        lightSpecularCoeff=0.0,
        physicsClientId=client,
    )
    rgba = np.asarray(result[2], dtype=np.uint8).reshape(size, size, 4)
    return np.ascontiguousarray(rgba[:, :, :3])


def to_one_channel(
    rgb: ImageArray,
    palette: Sequence[tuple[Rgb, int]],
) -> ImageArray:
    """Preprocess an RGB image to one channel by nearest-colour classification.

    Each pixel takes the level of the palette colour nearest to it (squared RGB distance;
    the first entry wins ties). List the background with level 0 to remove it.

    Args:
        rgb: ``(H, W, 3)`` uint8 image.
        palette: ``(colour, level)`` pairs, e.g. ``[(table, 0), (obstacle, 128), (rope, 255)]``.

    Returns:
        ``(H, W, 1)`` uint8 image.

    Raises:
        SimError: If ``rgb`` is not ``(H, W, 3)`` or the palette is empty.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise SimError(f"to_one_channel needs an (H, W, 3) image; got shape {rgb.shape}")
    if not palette:
        raise SimError("to_one_channel needs a non-empty palette of (colour, level) pairs")
    colours = np.array([c for c, _ in palette], dtype=np.int32)  # (K, 3)
    levels = np.array([lvl for _, lvl in palette], dtype=np.uint8)  # (K,)
    diff = rgb.astype(np.int32)[:, :, None, :] - colours[None, None, :, :]  # (H, W, K, 3)
    nearest = np.einsum("hwkc,hwkc->hwk", diff, diff).argmin(axis=2)  # (H, W)
    return levels[nearest][:, :, None]
