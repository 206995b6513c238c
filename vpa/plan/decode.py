"""Decoding: a latent path → the imagined observations, through the generator.

A path s_0 … s_K with noise z is decoded pair by pair: G(z, s_i, s_{i+1}) gives (o_i, o_{i+1});
waypoint i < K is the first image of pair i and the last waypoint the second image of pair
K - 1 (paper, III-B: "the CIGAN generator can be used to sequentially produce pairs"). Every
pair of every candidate path goes through G in one call (``batch_size`` rows at most);
``batch_size=1`` is the unbatched reference the benchmark compares against.

Shape legend: N paths, K transitions per path, S latent size, Z noise size, C channels.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from vpa.errors import PlanError
from vpa.images import to_tensor, to_uint8
from vpa.models.cigan import CIGAN


def generate_pairs(model: CIGAN, s: Tensor, s2: Tensor, z: Tensor, context: Tensor | None,
                   batch_size: int = 0) -> tuple[Tensor, Tensor]:
    """G(z, s, s2 [, context]) for many rows, ``batch_size`` rows per call (0: all at once).

    Args:
        model: the CIGAN (eval mode).
        s: (M, S).
        s2: (M, S).
        z: (M, Z).
        context: (1, C, 64, 64) or (M, C, 64, 64) obstacles image, or None.
        batch_size: rows per generator call; 0 puts every row in one call.

    Returns:
        (o, o2), each (M, C, 64, 64) in [-1, 1]; from a single call, views of G's output
        (not contiguous), since copying them would only cost time.
    """
    m = s.shape[0]
    step = m if batch_size <= 0 else batch_size
    firsts, seconds = [], []
    with torch.no_grad():
        for lo in range(0, m, max(step, 1)):
            hi = min(lo + step, m)
            ctx = None
            if context is not None and context.shape[0] == m:
                ctx = context[lo:hi]
            elif context is not None:
                ctx = context.expand(hi - lo, -1, -1, -1)
            o, o2 = model.generate(s[lo:hi], s2[lo:hi], z[lo:hi], ctx)
            firsts.append(o)
            seconds.append(o2)
    if len(firsts) == 1:
        return firsts[0], seconds[0]
    return torch.cat(firsts), torch.cat(seconds)


def decode_paths(model: CIGAN, latents: Tensor, z: Tensor, context: Tensor | None = None,
                 *, batch_size: int = 0) -> Tensor:
    """Imagined observations of N latent paths.

    Args:
        model: the CIGAN (eval mode).
        latents: (N, K+1, S) paths, K >= 1.
        z: (N, Z) one noise vector per path (held along it).
        context: (1, C, 64, 64) obstacles image for a C3IGAN, else None.
        batch_size: rows per generator call (0: all N·K pairs in one call).

    Returns:
        (N, K+1, C, 64, 64) waypoint images in [-1, 1].

    Raises:
        PlanError: a path has no transition.
    """
    n, k1, s_dim = latents.shape
    if k1 < 2:
        raise PlanError(f"a plan needs at least 2 waypoints (start and goal), got {k1}")
    k = k1 - 1
    s = latents[:, :-1].reshape(n * k, s_dim)  # (N·K, S)
    s2 = latents[:, 1:].reshape(n * k, s_dim)  # (N·K, S)
    zz = z.repeat_interleave(k, dim=0)  # (N, Z) -> (N·K, Z), path-major like s
    o, o2 = generate_pairs(model, s, s2, zz, context, batch_size)  # 2 x (N·K, C, 64, 64)
    c, h, w = o.shape[1:]
    o = o.view(n, k, c, h, w)
    last = o2.view(n, k, c, h, w)[:, -1:]  # (N, 1, C, H, W): second image of the last pair
    return torch.cat([o, last], dim=1)  # (N, K+1, C, H, W)


def reconstruct(model: CIGAN, image: np.ndarray, noise: np.ndarray,
                context: np.ndarray | None = None) -> np.ndarray:
    """The CIGAN's image of an observation: the first image of G(z, Q(o), Q(o)).

    Used to track an imagined plan with both of the inverse model's images drawn by G (the
    observation as G would draw it, beside G's waypoint), decoded with the plan's noise.

    Args:
        model: the CIGAN (eval mode).
        image: (H, W, C) uint8 observation.
        noise: (Z,) the plan's z.
        context: (H, W, C) uint8 obstacles image for a C3IGAN, else None.

    Returns:
        (H, W, C) uint8.
    """
    device = next(model.parameters()).device
    o = to_tensor(image, device)
    ctx = to_tensor(context, device) if context is not None and model.config.context else None
    z = torch.as_tensor(np.asarray(noise, dtype=np.float32), device=device).view(1, -1)
    with torch.no_grad():
        s = model.encode_q(o)
        first, _ = model.generate(s, s, z, ctx)
    return to_uint8(first)[0]
