"""Images between the log (uint8 HWC) and the models (float NCHW in [-1, 1]), in one place.

Every model reads ``to_tensor``'s output and every generated image leaves through ``to_uint8``,
so training, planning, acting and the baselines agree on the scaling.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from vpa.errors import PlanError

IMAGE_SIZE_PX = 64


def to_tensor(images: np.ndarray | Tensor, device: torch.device | str | None = None) -> Tensor:
    """uint8 (B, H, W, C) or (H, W, C) → float (B, C, H, W) in [-1, 1] (0 → -1, 255 → 1).

    Runs on ``device`` (default: where ``images`` are), so a uint8 batch moved to the GPU
    converts there.
    """
    x = torch.from_numpy(np.ascontiguousarray(images)) if isinstance(images, np.ndarray) \
        else images
    if x.ndim == 3:
        x = x[None]
    # Reorder as uint8 first (a quarter of the bytes), then convert contiguously: ~3x faster
    # than converting through the permuted view.
    nchw = x.permute(0, 3, 1, 2).contiguous()  # (B, C, H, W) uint8
    return uint8_to_model(nchw, device)


def uint8_to_model(x: Tensor, device: torch.device | str | None = None) -> Tensor:
    """uint8 tensor (channels already where the model wants them) → float in [-1, 1]."""
    if device is not None:
        x = x.to(device=device)
    return x.float().div_(127.5).sub_(1.0)


def to_uint8(images: Tensor) -> np.ndarray:
    """float (B, C, H, W) in [-1, 1] → uint8 (B, H, W, C)."""
    x = ((images.detach().clamp(-1.0, 1.0) + 1.0) * 127.5).round().to(torch.uint8)
    return x.permute(0, 2, 3, 1).cpu().numpy()  # (B, H, W, C)


def check_image(image: np.ndarray, channels: int, what: str) -> np.ndarray:
    """A uint8 (64, 64, channels) copy of ``image``; 3 → 1 channel by luminance if needed.

    Raises:
        PlanError: wrong size, dtype, or a 1-channel image where 3 are needed.
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = img[:, :, None]
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[:2] != (IMAGE_SIZE_PX, IMAGE_SIZE_PX):
        raise PlanError(f"{what}: expected a uint8 64×64 image, got {img.dtype} {img.shape}; "
                        "resize it to 64×64 (the models' input size)")
    if img.shape[2] == channels:
        return img.copy()
    if img.shape[2] == 3 and channels == 1:
        gray = img.astype(np.float32) @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
        return np.rint(gray).astype(np.uint8)[:, :, None]
    raise PlanError(f"{what}: the image has {img.shape[2]} channel(s), the model needs "
                    f"{channels}; use an image of the model's domain")
