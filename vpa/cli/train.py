"""``vpa train MODEL DATASET --preset P --out runs/NAME``."""

from __future__ import annotations

import argparse
import json

NAME = "train"
HELP = "train a model (cigan, inverse, classifier, vae) from a dataset; resumes a stopped run"


def _value(text: str) -> object:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``vpa train``."""
    p.add_argument("model", help="cigan | inverse | classifier | vae")
    p.add_argument("dataset", help="dataset folder (indexed on demand)")
    p.add_argument("--out", required=True, help="run directory (an existing run is resumed)")
    p.add_argument("--preset", default="small", help="debug | small | paper (default small)")
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--seed", type=int)
    p.add_argument("--max-steps-per-epoch", type=int)
    p.add_argument("--device", help="cpu | cuda | auto")
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--cigan", dest="cigan_model",
                   help="classifier: CIGAN run for negatives; inverse: CIGAN run whose images "
                        "of the targets replace half of them (ours)")
    p.add_argument("--cigan-images", choices=("target", "both"),
                   help="inverse with --cigan: the CIGAN draws the target (default) or both "
                        "images (vpa eval / vpa act then track from G's image of each "
                        "observation by themselves)")
    p.add_argument("--symmetries", choices=("none", "d4"),
                   help="inverse: turn or mirror each training pair and its action by one of "
                        "the square's 8 symmetries (d4; ours) or not (none, default)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="model config field, e.g. --set z_dim=0 --set context=true")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    """Run ``vpa train``."""
    from vpa.errors import SpecError
    from vpa.train import resolve, train

    overrides = {}
    for item in args.set:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise SpecError(f"--set {item!r}: expected KEY=VALUE, e.g. --set z_dim=0")
        overrides[key] = _value(text)
    cfg = resolve(args.model, args.dataset, args.out, args.preset, epochs=args.epochs,
                  batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                  max_steps_per_epoch=args.max_steps_per_epoch, device=args.device,
                  threads=args.threads, cigan_model=args.cigan_model,
                  cigan_images=args.cigan_images, symmetries=args.symmetries,
                  model_overrides=overrides or None)
    result = train(cfg, progress=not args.json)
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
