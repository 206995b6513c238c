"""Give a CIGAN run trained without BatchNorm recalibration the statistics planning needs.

    python tools/recalibrate_cigan.py runs/bw-cigan data/block-wall --out runs/bw-cigan-recal

`vpa train cigan` re-estimates G's and Q's BatchNorm running statistics on real frames
after every epoch (``vpa.models.cigan.recalibrate_batchnorm``), so its checkpoints decode real
frames' encodings in eval mode. A checkpoint trained without that step does not; this tool copies
the run folder to ``--out`` and recalibrates the copy's checkpoint from ``DATASET`` with the
same batches the trainer would use after its last epoch (the original run is not touched).
Prints the reconstruction error of Q's means on held-out pairs before and after, as JSON.
"""

from __future__ import annotations

import argparse
import itertools
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import torch

from vpa.errors import VpaError
from vpa.models.cigan import CIGAN, foreground_l1
from vpa.models.common import CONTEXT, NEXT_OBS, OBS
from vpa.plan.graph import CACHE_DIR
from vpa.train import checkpoint
from vpa.train.batches import load_train_data
from vpa.train.config import TrainConfig
from vpa.train.jobs import CiganJob, make_job


def held_out_l1(model: CIGAN, batches: list[dict[str, torch.Tensor]]) -> float:
    """Mean L1 of G(z, Q(o), Q(o')) against held-out pairs, in eval mode (the planner's)."""
    model.eval()
    errs = []
    with torch.no_grad():
        for b in batches:
            o, o2 = model.generate(model.encode_q(b[OBS]), model.encode_q(b[NEXT_OBS]), None,
                                   b.get(CONTEXT) if model.config.context else None,
                                   generator=torch.Generator().manual_seed(0))
            errs.append(foreground_l1(torch.cat([o, o2]), torch.cat([b[OBS], b[NEXT_OBS]]),
                                      model.scene_image()))
    return float(torch.cat(errs).mean())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path, help="a finished `vpa train cigan` run folder")
    ap.add_argument("dataset", type=Path, help="the dataset it was trained on")
    ap.add_argument("--out", type=Path, required=True, help="new run folder (must not exist)")
    args = ap.parse_args(argv)
    try:
        if args.out.exists():
            raise VpaError(f"{args.out} exists; choose a new --out (runs are not overwritten)")
        cfg = TrainConfig.from_dict(json.loads((args.run / "config.json").read_text()))
        last = args.run / checkpoint.CKPT_DIR / checkpoint.LAST
        payload = checkpoint.load(last)
        if payload.get("model_name") != "cigan":
            raise VpaError(f"{args.run}: not a CIGAN run (model {payload.get('model_name')!r})")
        from vpa.train.checkpoint import load_model

        model = load_model(args.run)
        assert isinstance(model, CIGAN)
        data = load_train_data(args.dataset, seed=cfg.seed, val_fraction=cfg.val_fraction)
        if data.index_hash and (args.run / "provenance.json").is_file():
            trained = json.loads((args.run / "provenance.json").read_text()).get("index_hash")
            if trained and trained != data.index_hash:
                raise VpaError(f"{args.dataset} is not the dataset {args.run} was trained on "
                               "(index hash differs); pass that dataset")
        epoch = int(payload["epoch"])
        job = make_job(cfg, data, torch.device("cpu"))
        assert isinstance(job, CiganJob)
        job.model = model  # the trained model, as the saved model.json builds it
        val = list(itertools.islice(data.batches("pairs", "val", cfg.batch_size,
                                                 np.random.default_rng(1),
                                                 context=job.needs_context), 8))
        before = held_out_l1(model, val)
        # the trainer's batches and random source after its last epoch
        pairs = job.recalibrate(epoch, torch.Generator().manual_seed(cfg.seed * 7919 + epoch))
        after = held_out_l1(model, val)
        tmp = args.out.with_name(args.out.name + ".partial")
        if tmp.exists():
            shutil.rmtree(tmp)
        # a graph cache is keyed by the old checkpoint: it would never be read again
        shutil.copytree(args.run, tmp, ignore=shutil.ignore_patterns(CACHE_DIR))
        payload["model"] = model.state_dict()
        torch.save(payload, tmp / checkpoint.CKPT_DIR / checkpoint.LAST)
        run_cfg = json.loads((tmp / "config.json").read_text())
        run_cfg["out"] = str(args.out)  # so `vpa train --out NEW` resumes the copy
        (tmp / "config.json").write_text(json.dumps(run_cfg, indent=2, sort_keys=True) + "\n")
        tmp.rename(args.out)
    except (VpaError, OSError, ValueError, KeyError) as exc:
        print(f"recalibrate_cigan: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({"run": str(args.out), "pairs": pairs, "held_out_l1_before": before,
                      "held_out_l1_after": after}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
