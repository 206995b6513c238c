"""``vpa train MODEL DATASET --preset P --out runs/NAME [--set KEY=VALUE ...]``.

    vpa train cigan datasets/rope --out runs/rope-cigan --set net.recon_weight=5
    vpa train tracker datasets/bw --cigan runs/bw-cigan --out runs/bw-tracker
"""

from __future__ import annotations

import argparse
import json

from vpa.cli._options import add_flags, add_set, flag_values
from vpa.train.config import ModelKind, TrainConfig

NAME = "train"
HELP = ("train a model (cigan, inverse, classifier, vae, or tracker: the inverse model on a "
        "CIGAN's image pairs) from a dataset; resumes a stopped run")

# The settings with a flag of their own; every field (and the model's, under net.) by --set.
FLAGS = ("epochs", "batch_size", "lr", "seed", "max_steps_per_epoch", "device", "threads",
         "cigan_model", "cigan_images", "symmetries")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``vpa train``."""
    p.add_argument("model", help=" | ".join(m.value for m in ModelKind))
    p.add_argument("dataset", help="dataset folder (indexed on demand)")
    p.add_argument("--out", required=True, help="run directory (an existing run is resumed)")
    add_flags(p, TrainConfig, ("preset",))
    add_flags(p, TrainConfig, FLAGS, flags={"cigan_model": "--cigan"},
              defaults={k: "the preset's" for k in ("epochs", "batch_size", "lr",
                                                    "max_steps_per_epoch", "device")})
    add_set(p, "net.z_dim=0 --set net.recon_fg_share=0.05 --set beta2=0.99",
            "TrainConfig field (the model's own under net.)")
    p.add_argument("--nproc", type=int, default=1,
                   help="training processes on this machine (DistributedDataParallel: gloo "
                        "on the CPU, NCCL on CUDA; --batch-size stays the global batch); "
                        "the same as `torchrun --nproc-per-node N -m vpa train ...`")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    """Run ``vpa train``."""
    import os

    from vpa.train import resolve, train
    from vpa.train.distributed import launch, world_from_env

    if args.nproc != 1 and "WORLD_SIZE" not in os.environ:
        return launch(args.nproc, _without_nproc(args.argv))

    preset = flag_values(args, TrainConfig, ("preset",)).get("preset", "small")
    cfg = resolve(args.model, args.dataset, args.out, preset, sets=args.set,
                  **flag_values(args, TrainConfig, FLAGS))
    result = train(cfg, progress=not args.json)
    if not world_from_env().is_main:  # rank 0 reports for every process
        return 0
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    else:
        final = ", ".join(f"{k}={v:.4g}" for k, v in result.final.items())
        print(f"trained {result.model} for {result.epochs} epochs ({result.steps} steps) in "
              f"{result.seconds:.1f} s → {result.run_dir}")
        if final:
            print(f"held-out: {final}")
        print(f"look at it: {result.run_dir}/losses.png, {result.run_dir}/samples/")
    return 0


def _without_nproc(argv: list[str]) -> list[str]:
    """The command line less its ``--nproc N`` (each launched process is one rank)."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--nproc":
            skip = True
        elif not a.startswith("--nproc="):
            out.append(a)
    return out
