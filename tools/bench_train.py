"""Benchmark training: optimisation steps/s per model and preset, and the data-wait share.

    python tools/bench_train.py                       # debug + small, batch 64, own data
    python tools/bench_train.py --paper               # + the paper preset (slow on a CPU)
    python tools/bench_train.py --dataset datasets/two-block --threads 1 --json

For every (model, preset) the job is built exactly as ``vpa train`` builds it and its step is
timed on the job's own batches, the way the trainer's epoch loop times it: the wait for the
next batch (``data``) apart from the update (``step``). The data-wait share is data / (data +
step), the figure the trainer reports as ``data_wait_share``; target < 5%.

``classifier+cigan`` is the classifier with generated negatives (``--cigan``), drawn from an
untrained CIGAN of the same preset (the cost does not depend on what it learned).

Without ``--dataset`` a two-block dataset is recorded into a temporary folder with our own
recorders (40 labelled + 40 observation episodes of 20 transitions).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vpa.record.recorder import record  # noqa: E402
from vpa.record.spec import load_spec  # noqa: E402
from vpa.train import resolve  # noqa: E402
from vpa.train.batches import TrainData, load_train_data  # noqa: E402
from vpa.train.checkpoint import save  # noqa: E402
from vpa.train.jobs import Job, make_job  # noqa: E402

MODELS = ("cigan", "inverse", "classifier", "classifier+cigan", "vae")
TARGET_WAIT = 0.05


def record_dataset(folder: Path, episodes: int) -> None:
    """Two-block, ``episodes`` labelled + ``episodes`` observation episodes (our recorders)."""
    for name in ("two-block-random-poke", "two-block-human"):
        spec = load_spec(ROOT / "recorders" / f"{name}.toml").with_overrides(episodes=episodes)
        record(spec, folder, workers=1, progress=False)


def batches_forever(job: Job) -> Iterator[dict[str, torch.Tensor]]:
    """The job's training batches, epoch after epoch (as the trainer draws them)."""
    epoch = 0
    while True:
        yield from job.batches("train", epoch)
        epoch += 1


def bench_job(model: str, preset: str, dataset: Path, data: TrainData, work: Path, *,
              batch_size: int, steps: int, warmup: int, device: str) -> dict[str, Any]:
    """Time ``steps`` steps (after ``warmup``) of one job."""
    extra: dict[str, Any] = {}
    name = model
    if model == "classifier+cigan":
        name = "classifier"
        gan_cfg = resolve("cigan", str(dataset), str(work / "gan"), preset)
        gan = make_job(gan_cfg, data, torch.device("cpu"))
        save(work / f"gan-{preset}" / "checkpoints" / "last.pt", model_name="cigan",
             model=gan.model, optimizers={}, epoch=0, step=0)
        extra["cigan_model"] = str(work / f"gan-{preset}")
    cfg = resolve(name, str(dataset), str(work / "run"), preset, batch_size=batch_size,
                  max_steps_per_epoch=0, device=device, **extra)
    dev = torch.device(_auto() if cfg.device == "auto" else cfg.device)
    torch.manual_seed(0)
    job = make_job(cfg, data, dev)
    opt = job.optimizers()
    gen = torch.Generator(device=dev).manual_seed(0)
    it = batches_forever(job)
    wait = compute = 0.0
    for i in range(warmup + steps):
        t0 = time.perf_counter()
        batch = next(it)
        t1 = time.perf_counter()
        job.step(batch, opt, 0, gen)
        if dev.type == "cuda":
            torch.cuda.synchronize()
        t2 = time.perf_counter()
        if i >= warmup:
            wait += t1 - t0
            compute += t2 - t1
    total = wait + compute
    params = sum(p.numel() for p in job.model.parameters())
    return {"model": model, "preset": preset, "device": str(dev), "batch_size": batch_size,
            "steps": steps, "steps_per_s": steps / total, "ms_per_step": 1e3 * total / steps,
            "data_ms_per_batch": 1e3 * wait / steps, "data_wait_share": wait / total,
            "params": params}


def _auto() -> str:
    return "cuda" if torch.cuda.is_available() else "cpu"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", type=Path, help="dataset folder (default: record one)")
    p.add_argument("--episodes", type=int, default=40,
                   help="episodes per stream when recording (default 40)")
    p.add_argument("--models", default=",".join(MODELS), help=f"default {','.join(MODELS)}")
    p.add_argument("--presets", default="debug,small", help="default debug,small")
    p.add_argument("--paper", action="store_true", help="add the paper preset")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--steps", type=int, default=20, help="timed steps per job (default 20)")
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    p.add_argument("--device", default="cpu", help="cpu | cuda | auto")
    p.add_argument("--json", action="store_true", help="the table, then one JSON line")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    presets = args.presets.split(",") + (["paper"] if args.paper else [])
    models = args.models.split(",")
    bad = sorted(set(models) - set(MODELS))
    if bad:
        p.error(f"unknown model(s) {bad}; choose from {list(MODELS)}")
    with contextlib.ExitStack() as stack:
        work = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="bench-train-")))
        dataset = args.dataset
        if dataset is None:
            dataset = work / "two-block"
            record_dataset(dataset, args.episodes)
        data = load_train_data(dataset)
        rows = []
        print(f"dataset {dataset}: {data.count('pairs', 'train')} training pairs, "
              f"{data.count('labelled', 'train')} labelled; torch threads "
              f"{torch.get_num_threads()}", flush=True)
        head = (f"{'model':17s} {'preset':6s} {'device':6s} {'params':>9s} {'steps/s':>8s} "
                f"{'ms/step':>8s} {'data ms':>8s} {'wait %':>7s}")
        print(head)
        print("-" * len(head), flush=True)
        for preset in presets:
            for model in models:
                r = bench_job(model, preset, dataset, data, work, batch_size=args.batch_size,
                              steps=args.steps, warmup=args.warmup, device=args.device)
                rows.append(r)
                flag = "" if r["data_wait_share"] < TARGET_WAIT else "  > target"
                print(f"{model:17s} {preset:6s} {r['device']:6s} {r['params']:9d} "
                      f"{r['steps_per_s']:8.2f} {r['ms_per_step']:8.1f} "
                      f"{r['data_ms_per_batch']:8.2f} {100 * r['data_wait_share']:6.2f}%{flag}",
                      flush=True)
    worst = max(r["data_wait_share"] for r in rows)
    print(f"worst data-wait share {100 * worst:.2f}% (target < {100 * TARGET_WAIT:.0f}%)")
    if args.json:
        print(json.dumps({"rows": rows, "worst_data_wait_share": worst,
                          "threads": torch.get_num_threads(),
                          "settings": {k: (str(v) if isinstance(v, Path) else v)
                                       for k, v in vars(args).items()}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
