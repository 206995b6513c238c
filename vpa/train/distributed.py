"""Training on several processes: DistributedDataParallel, gloo on the CPU, NCCL on CUDA.

    torchrun --nproc-per-node 2 -m vpa train inverse datasets/bw --out runs/bw-inv
    vpa train inverse datasets/bw --out runs/bw-inv --nproc 2      # the same, launched here

``batch_size`` stays the global batch: every process takes one contiguous share of each
global batch (the same sorted rows one process would use, :func:`shard_rows`), and the noise a
step draws is drawn for the global batch and sliced the same way
(:func:`vpa.models.common.noise_shard`), so N processes follow the trajectory of one process
with the same batch, within float tolerance. Gradients are averaged by DDP; BatchNorm layers
normalise over the global batch in a training step (:class:`SyncedBatchNorm`); dropout masks
are drawn for the global batch too (:class:`ShardedDropout`). Rank 0 alone writes the run
directory (config, checkpoints, metrics, pictures); every rank reads a checkpoint to resume.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import Tensor, nn

from vpa.errors import TrainError
from vpa.models.common import current_noise_shard


@dataclass(frozen=True)
class World:
    """This process's place among the training processes.

    Attributes:
        rank: global rank (0 writes the run).
        size: number of processes (1: not distributed).
        local_rank: rank on this node (its CUDA device).
    """

    rank: int = 0
    size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        """Whether this process writes the run directory and shows progress."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        """More than one process."""
        return self.size > 1


def world_from_env() -> World:
    """The world torchrun describes (``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``); one process
    otherwise."""
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size <= 1:
        return World()
    return World(int(os.environ.get("RANK", "0")), size, int(os.environ.get("LOCAL_RANK", "0")))


def setup(device: torch.device, world: World) -> torch.device:
    """Join the process group (gloo on the CPU, NCCL on CUDA); this rank's device.

    Raises:
        TrainError: the group cannot be joined.
    """
    if not world.distributed:
        return device
    if device.type == "cuda":
        device = torch.device("cuda", world.local_rank)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        try:
            dist.init_process_group("nccl" if device.type == "cuda" else "gloo",
                                    rank=world.rank, world_size=world.size)
        except (RuntimeError, ValueError) as exc:
            raise TrainError(f"cannot join the {world.size} training processes ({exc}); "
                             "launch with torchrun or vpa train --nproc N") from exc
    return device


def teardown(world: World) -> None:
    """Leave the process group."""
    if world.distributed and dist.is_initialized():
        dist.destroy_process_group()


def barrier(world: World) -> None:
    """Wait for every rank (no-op for one process)."""
    if world.distributed:
        dist.barrier()


def check_batch(batch_size: int, world: World) -> None:
    """The global batch must split evenly over the processes.

    Raises:
        TrainError: it does not.
    """
    if world.distributed and batch_size % world.size:
        raise TrainError(f"batch_size {batch_size} does not split over {world.size} processes; "
                         f"use a multiple of {world.size}")


def shard_rows(rows: np.ndarray, world: World) -> np.ndarray:
    """This rank's contiguous share of one global batch's rows.

    A last batch that does not split evenly loses its ``len % size`` last rows (every rank
    must hold the same count for the gradient mean to be the global batch's).
    """
    if not world.distributed:
        return rows
    k = len(rows) // world.size
    return rows[world.rank * k:(world.rank + 1) * k]


def mean_over_ranks(logged: dict[str, float], world: World) -> dict[str, float]:
    """The ranks' mean of each logged scalar (the global batch's figure)."""
    if not world.distributed or not logged:
        return logged
    keys = sorted(logged)
    t = torch.tensor([logged[k] for k in keys], dtype=torch.float64)
    if dist.get_backend() == "nccl":
        t = t.cuda()
    dist.all_reduce(t)
    return {k: float(v) / world.size for k, v in zip(keys, t.tolist(), strict=True)}


class SyncedBatchNorm(nn.modules.batchnorm._BatchNorm):
    """BatchNorm whose training statistics are those of the global batch, on any device.

    Synchronised inside a sharded training step only (:func:`vpa.models.common.noise_shard`),
    where each rank holds a share of the batch: outside it (the CIGAN's BatchNorm
    recalibration) every rank holds the whole batch, and summing it over the ranks would
    count it N times. (:class:`torch.nn.SyncBatchNorm` syncs whenever it trains, and needs
    a GPU.) The sums and the sample count go through one differentiable all-reduce
    (``torch.distributed.nn``), so gradients flow through the statistics as in one process.
    """

    def forward(self, x: Tensor) -> Tensor:
        if not (self.training and current_noise_shard() is not None
                and dist.is_available() and dist.is_initialized()):
            return super().forward(x)
        from torch.distributed.nn.functional import all_reduce

        dims = [0, *range(2, x.dim())]
        c = x.shape[1]
        n_local = x.numel() // c
        stats = torch.cat([x.sum(dims), (x * x).sum(dims),
                           torch.full((1,), float(n_local), dtype=x.dtype, device=x.device)])
        stats = all_reduce(stats)  # (2C + 1,) sums over every rank
        n = stats[-1]
        mean = stats[:c] / n
        var = (stats[c:2 * c] / n - mean * mean).clamp_min(0)  # biased, as batch_norm uses
        if self.track_running_stats and self.running_mean is not None:
            assert self.running_var is not None and self.num_batches_tracked is not None
            with torch.no_grad():
                self.num_batches_tracked += 1
                m = (1.0 / float(self.num_batches_tracked) if self.momentum is None
                     else self.momentum)
                unbiased = var * (n / (n - 1).clamp_min(1))
                self.running_mean.mul_(1 - m).add_(m * mean.detach())
                self.running_var.mul_(1 - m).add_(m * unbiased.detach())
        shape = (1, c) + (1,) * (x.dim() - 2)
        y = (x - mean.view(shape)) * torch.rsqrt(var.view(shape) + self.eps)
        if self.affine:
            y = y * self.weight.view(shape) + self.bias.view(shape)
        return y

    def _check_input_dim(self, x: Tensor) -> None:
        if x.dim() < 2:
            raise ValueError(f"expected at least 2D input, got {x.dim()}D")


def synchronise_batchnorm(module: nn.Module) -> nn.Module:
    """``module`` with every BatchNorm layer a :class:`SyncedBatchNorm`.

    The layers' parameters and buffers are kept (the same tensors), so optimisers and
    checkpoints see the same state.
    """
    if isinstance(module, nn.modules.batchnorm._BatchNorm) and not isinstance(
            module, SyncedBatchNorm):
        new = SyncedBatchNorm(module.num_features, module.eps, module.momentum, module.affine,
                              module.track_running_stats)
        if module.affine:
            new.weight, new.bias = module.weight, module.bias
        new.running_mean = module.running_mean
        new.running_var = module.running_var
        new.num_batches_tracked = module.num_batches_tracked
        new.train(module.training)
        return new
    for name, child in module.named_children():
        setattr(module, name, synchronise_batchnorm(child))
    return module


class ShardedDropout(nn.Dropout):
    """Dropout whose mask is drawn for the global batch and sliced to this rank.

    The mask is made as torch's CPU dropout makes it (``bernoulli_(1 - p)`` on the input's
    shape, then scaled), on the global batch's shape, so each row is dropped as it is in one
    process (inside :func:`vpa.models.common.noise_shard`; plain dropout elsewhere).
    """

    def forward(self, x: Tensor) -> Tensor:
        shard = current_noise_shard()
        if not self.training or shard is None or self.p == 0:
            return super().forward(x)
        rank, size = shard
        b = x.shape[0]
        noise = torch.empty((b * size, *x.shape[1:]), dtype=x.dtype, device=x.device)
        noise = noise.bernoulli_(1 - self.p)[rank * b:(rank + 1) * b]
        if self.p == 1:
            return x * noise
        return x * noise.div_(1 - self.p)


def shard_dropout(module: nn.Module) -> nn.Module:
    """``module`` with every :class:`torch.nn.Dropout` a :class:`ShardedDropout`."""
    if type(module) is nn.Dropout:
        return ShardedDropout(module.p)
    for name, child in module.named_children():
        setattr(module, name, shard_dropout(child))
    return module


class _Losses(nn.Module):
    """What DDP wraps: a model and a loss function called on it (the forward DDP sees)."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, fn: Callable[..., Any], batch: Any, **kw: Any) -> Any:
        return fn(self.model, batch, **kw)


def wrap(model: nn.Module, device: torch.device) -> nn.Module:
    """DistributedDataParallel over ``model``; call it as ``ddp(loss_fn, batch, **kw)``.

    ``find_unused_parameters``: a GAN's D step leaves G without gradients and its G step
    freezes D.
    """
    from torch.nn.parallel import DistributedDataParallel

    ids = [device.index] if device.type == "cuda" else None
    return DistributedDataParallel(_Losses(model), device_ids=ids,
                                   find_unused_parameters=True)


def free_port() -> int:
    """A free TCP port on 127.0.0.1 (for the processes' rendezvous)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def launch(nproc: int, argv: Sequence[str]) -> int:
    """Run ``vpa ARGV`` on ``nproc`` processes of this machine through torchrun; its exit code.

    Raises:
        TrainError: ``nproc`` < 1.
    """
    if nproc < 1:
        raise TrainError(f"--nproc {nproc}: must be >= 1")
    cmd = [sys.executable, "-m", "torch.distributed.run", f"--nproc-per-node={nproc}",
           "--nnodes=1", "--master-addr=127.0.0.1", f"--master-port={free_port()}",
           "-m", "vpa", *argv]
    return subprocess.call(cmd)
