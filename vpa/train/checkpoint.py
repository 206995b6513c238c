"""Checkpoints: tensors and plain values only, loaded with ``weights_only=True``.

A checkpoint is data, never code: model and optimiser state dicts, the epoch and step, and
the model config as a dict (to rebuild the architecture through the model registry).
"""

from __future__ import annotations

import json
import os
import pickle
import re
from pathlib import Path
from typing import Any

import torch
from torch import nn

from vpa.errors import ModelError
from vpa.models.registry import build_model

CKPT_DIR = "checkpoints"
LAST = "last.pt"


def save(path: Path, *, model_name: str, model: nn.Module,
         optimizers: dict[str, torch.optim.Optimizer], epoch: int, step: int) -> None:
    """Write a checkpoint atomically (temp file, fsync, rename)."""
    payload = {
        "format": 1,
        "model_name": model_name,
        # JSON round trip: plain values only (a numpy scalar would not load weights_only)
        "model_config": json.loads(json.dumps(model.config.to_dict())),  # type: ignore
        "model": model.state_dict(),
        "optimizers": {k: o.state_dict() for k, o in optimizers.items()},
        "epoch": epoch,
        "step": step,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(payload, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load(path: Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint (never unpickles code).

    Raises:
        ModelError: missing, truncated or not a vpa checkpoint.
    """
    if not path.is_file():
        raise ModelError(f"{path}: no checkpoint; train first (`vpa train ...`)")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises assorted errors on a bad file
        raise ModelError(f"{path}: not a readable vpa checkpoint ({_why(exc)})") from None
    if not isinstance(payload, dict) or payload.get("format") != 1:
        raise ModelError(f"{path}: not a vpa checkpoint (format 1)")
    return payload


def _why(exc: Exception) -> str:
    """One line of ours for torch's refusal (whose message is a paragraph advising
    ``weights_only=False``, which is exactly what a checkpoint must never need)."""
    text = str(exc)
    if isinstance(exc, pickle.UnpicklingError):
        detail = text.split("WeightsUnpickler error:", 1)[-1] if (
            "WeightsUnpickler error:" in text) else ""
        first = next((ln.strip() for ln in detail.splitlines() if ln.strip()), "")
        if first.startswith("Unsupported operand") or not first:
            return "its bytes are not a torch checkpoint"
        found = re.search(r"GLOBAL (\S+)", first)
        what = f" ({found.group(1)})" if found else ""
        return (f"it holds Python objects{what}, not only tensors and plain values; vpa never "
                "unpickles code: use a checkpoint `vpa train` wrote")
    if "zip archive" in text or "central directory" in text:
        return "cut short or corrupt: not a complete torch zip archive; restore or retrain it"
    first = next((ln.strip() for ln in text.splitlines() if ln.strip()), type(exc).__name__)
    return first[:200]


def checkpoint_path(path: str | Path) -> Path:
    """The checkpoint file meant by ``path``: itself, or a run directory's last checkpoint."""
    p = Path(path)
    return p / CKPT_DIR / LAST if p.is_dir() else p


def load_model(path: str | Path, map_location: str | torch.device = "cpu") -> nn.Module:
    """Rebuild a model from a checkpoint file or a run directory (its last checkpoint).

    Args:
        path: a checkpoint file or a run directory.
        map_location: device for the weights.

    Returns:
        The model, in eval mode.

    Raises:
        ModelError: no checkpoint, not a vpa checkpoint, or weights that do not match its
            config.
    """
    p = checkpoint_path(path)
    payload = load(p, map_location)
    try:
        model = build_model(payload["model_name"], payload["model_config"])
    except KeyError as exc:
        raise ModelError(f"{p}: checkpoint lacks {exc}; not a vpa model checkpoint") from exc
    try:
        model.load_state_dict(payload["model"])
    except RuntimeError as exc:
        raise ModelError(f"{p}: weights do not match the saved config: {exc}") from exc
    model.eval()
    return model
