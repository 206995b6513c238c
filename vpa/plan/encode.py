"""Encoding: image → latent state, by optimisation through the generator (paper, III-B).

Kurutach et al. search for the latent whose generated image is closest (absolute pixel
difference) to the observation. Here every image gets ``restarts`` starts, optimised together
in one batch: restart 0 is the posterior mean Q(s|o) (when ``init="q"``), the others Q's mean
plus Gaussian jitter (or prior samples with ``init="prior"``). What is optimised is (s, z);
the objective is the mean L1 between the target and both images of the "standing still" pair
G(z, s, s) (a plan's start is the first image of a generated pair and its goal the second, so
both must look like the target); for a model trained with the balanced reconstruction it
weighs object and scene pixels alike (``vpa.models.cigan.foreground_l1``). The best restart
over all iterations wins.

Shape legend: B images, R restarts, S latent size, Z noise size, C channels.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from vpa.errors import PlanError
from vpa.images import to_tensor, to_uint8
from vpa.models.cigan import CIGAN, foreground_l1
from vpa.plan.config import EncodeConfig as EncodeConfig  # re-exported
from vpa.plan.config import EncodeInit


@dataclass
class Encoding:
    """The latent found for one image.

    Attributes:
        latent: s, (S,) float32.
        noise: z of the best restart, (Z,) float32.
        error: the objective at the winner, in [0, 1] intensity units: the mean absolute
            pixel error, or its foreground/background balance (see the module docstring)
            (0.01 ≈ 2.5 grey levels).
        q_error: the same for the posterior mean Q(s|o) alone (before optimisation); equals
            ``error``'s scale, so ``q_error - error`` is what the optimisation bought.
        image: the reconstruction G(z, s, s)'s first image, uint8 (H, W, C).
    """

    latent: np.ndarray
    noise: np.ndarray
    error: float
    q_error: float
    image: np.ndarray

    def to_dict(self) -> dict[str, object]:
        """JSON-able summary (no image)."""
        return {"latent": self.latent.tolist(), "error": self.error, "q_error": self.q_error}


@contextlib.contextmanager
def no_param_grad(*modules: nn.Module | None) -> Iterator[None]:
    """Turn off gradients of the modules' parameters (inputs still get theirs)."""
    params = [p for m in modules if m is not None for p in m.parameters()]
    saved = [p.requires_grad for p in params]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in zip(params, saved, strict=True):
            p.requires_grad_(flag)


def _pixel_l1(model: CIGAN, s: Tensor, z: Tensor, target: Tensor,
              context: Tensor | None) -> tuple[Tensor, Tensor]:
    """Per-row L1 of both images of G(z, s, s) against ``target``: (N,), and the first image.

    A model trained with the balanced reconstruction keeps a scene image; then the L1 weighs
    object and scene pixels alike (``foreground_l1``), as in its training.
    """
    o, o2 = model.generate(s, s, z, context)  # 2 x (N, C, 64, 64)
    scene = model.scene_image()
    err = 0.5 * (foreground_l1(o, target, scene) + foreground_l1(o2, target, scene))
    return err, o


def encode(model: CIGAN, images: np.ndarray, *, context: np.ndarray | None = None,
           config: EncodeConfig | None = None, generator: torch.Generator | None = None
           ) -> list[Encoding]:
    """Encode uint8 images into latent states (every image and restart in one batch).

    Args:
        model: a CIGAN in eval mode (BatchNorm uses its running statistics).
        images: uint8 (B, 64, 64, C) or (64, 64, C).
        context: uint8 (64, 64, C) obstacles image; required iff the model is a C3IGAN.
        config: restarts, steps, learning rate, initialisation.
        generator: random source for the restarts (on the model's device).

    Returns:
        One :class:`Encoding` per image.

    Raises:
        PlanError: a C3IGAN without a context, or a context given to a plain CIGAN.
    """
    cfg = config or EncodeConfig()
    problems = cfg.problems()
    if problems:
        raise PlanError("; ".join(problems))
    mc = model.config
    if mc.context != (context is not None):
        need = "a context image (the obstacles alone)" if mc.context else "no context image"
        raise PlanError(f"encoding: this model needs {need} (CIGANConfig.context={mc.context})")
    device = next(model.parameters()).device
    target = to_tensor(images, device)  # (B, C, 64, 64)
    b, r, s_dim, z_dim = target.shape[0], cfg.restarts, mc.s_dim, mc.z_dim
    rows = target.repeat_interleave(r, dim=0)  # (B·R, C, 64, 64), image-major
    ctx = None
    if context is not None:
        ctx = to_tensor(context, device).expand(b * r, -1, -1, -1)  # (B·R, C, 64, 64)

    def randn(*shape: int) -> Tensor:
        return torch.randn(*shape, generator=generator, device=device)

    with torch.no_grad():
        q_mean = model.encode_q(target)  # (B, S)
        z0 = randn(b * r, z_dim)  # (B·R, Z)
        q_err, _ = _pixel_l1(model, q_mean.repeat_interleave(r, 0), z0, rows, ctx)
        q_err = q_err.view(b, r)[:, 0]  # (B,): restart 0's noise
        if cfg.init is EncodeInit.Q:
            s0 = q_mean.repeat_interleave(r, dim=0) + cfg.jitter * randn(b * r, s_dim)
            s0.view(b, r, s_dim)[:, 0] = q_mean  # restart 0: Q's mean itself
        else:
            s0 = randn(b * r, s_dim)
    s = s0.clone().requires_grad_(True)
    z = z0.clone().requires_grad_(z_dim > 0)
    best_err = torch.full((b * r,), float("inf"), device=device)
    best_s, best_z = s0.clone(), z0.clone()
    params = [s, z] if z_dim > 0 else [s]
    opt = torch.optim.Adam(params, lr=cfg.lr)
    with no_param_grad(model), torch.enable_grad():
        for it in range(cfg.steps + 1):
            err, _ = _pixel_l1(model, s, z, rows, ctx)  # (B·R,)
            with torch.no_grad():  # keep the best iterate of every restart
                better = err < best_err
                best_err = torch.where(better, err, best_err)
                best_s[better] = s[better]
                best_z[better] = z[better]
            if it == cfg.steps:
                break
            opt.zero_grad(set_to_none=True)
            err.sum().backward()  # rows are independent: each gets its own gradient
            opt.step()
    with torch.no_grad():
        pick = best_err.view(b, r).argmin(dim=1)  # (B,)
        flat = torch.arange(b, device=device) * r + pick  # (B,) rows of the winners
        win_s, win_z = best_s[flat], best_z[flat]
        _, recon = _pixel_l1(model, win_s, win_z, target, None if ctx is None else ctx[:b])
    out = []
    imgs = to_uint8(recon)
    errs = (best_err[flat] / 2.0).tolist()  # [-1, 1] units → [0, 1] intensity
    for i in range(b):
        out.append(Encoding(latent=win_s[i].cpu().numpy().astype(np.float32),
                            noise=win_z[i].cpu().numpy().astype(np.float32),
                            error=float(errs[i]), q_error=float(q_err[i]) / 2.0, image=imgs[i]))
    return out

