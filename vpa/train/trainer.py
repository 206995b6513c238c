"""The one trainer: seeding, optimisers, checkpoint/resume, progress, metrics, pictures.

    result = train(resolve("inverse", "datasets/bw", "runs/bw-inverse", preset="small"))

A run directory holds ``config.json`` (resolved config), ``model.json`` (model config),
``provenance.json`` (seed, dataset index hash, the episode ids of each split, vpa version, and
for a classifier the CIGAN checkpoint it drew negatives from), ``checkpoints/last.pt``
(rewritten every ``checkpoint_every`` epochs and at the end), ``metrics.parquet``,
``losses.png``, ``samples/epoch_NNN.png`` and ``result.json``. Re-running the same command
resumes from the last checkpoint; randomness is re-seeded from (seed, epoch) at every epoch
start, so a resumed run equals an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vpa import __version__
from vpa.config import Config, describe_difference
from vpa.errors import RunMismatchError, SpecError, TrainError, VpaError
from vpa.models.common import noise_shard
from vpa.train import artifacts, checkpoint, distributed
from vpa.train.batches import TrainData, load_train_data
from vpa.train.config import TrainConfig
from vpa.train.distributed import World
from vpa.train.jobs import Job, check_job, make_job


@dataclass
class Result:
    """What a finished (or resumed-and-finished) run reports."""

    run_dir: str
    model: str
    epochs: int
    steps: int
    seconds: float
    final: dict[str, float] = field(default_factory=dict)
    resumed_from_epoch: int = 0
    data_wait_share: float = 0.0
    steps_per_s: float = 0.0
    """Optimisation steps per second of this call, data waits included (not evaluation)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-able."""
        return dict(self.__dict__)


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise TrainError("device 'cuda' requested but torch sees no CUDA device; use --device cpu")
    return torch.device(name)


def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


# Fields a resumed run may change: how long to train and where and how fast to compute.
RESUMABLE_CHANGES = ("epochs", "threads", "device")


def _check_resume(run: Path, cfg: TrainConfig) -> None:
    path = run / "config.json"
    try:
        data = json.loads(path.read_text())
        if isinstance(data, dict) and "model_overrides" in data:  # its name before ``net``
            data["net"] = data.pop("model_overrides")
        saved = TrainConfig.from_dict(data).to_dict()  # a field added since: its default
    except (OSError, ValueError, TypeError, VpaError) as exc:
        raise TrainError(f"{run} is not a vpa training run ({path}: {exc}); choose another "
                         "--out") from exc
    mine = cfg.to_dict()
    # With a model.json the model's resolved config is compared instead (_check_same_model):
    # the same model may be asked for with other settings once a preset's defaults change.
    exempt = RESUMABLE_CHANGES + (("net",) if (run / "model.json").is_file() else ())
    differ = describe_difference(saved, mine, exempt)
    if differ is not None:
        raise RunMismatchError(f"{run} is a run with a different config ({differ}); resume "
                               "with the same settings or choose another --out")


def _check_same_data(run: Path, data: TrainData) -> None:
    """A resumed run must go on with the data it started on (its provenance would lie)."""
    path = run / "provenance.json"
    if not path.is_file():
        return
    try:
        saved = json.loads(path.read_text()).get("index_hash")
    except (OSError, ValueError, AttributeError) as exc:
        raise TrainError(f"{path} is unreadable ({exc}); choose another --out") from exc
    if saved != data.index_hash:
        raise TrainError(f"{run} was trained on another version of the dataset (index hash "
                         f"{str(saved)[:12]}…, now {data.index_hash[:12]}…); train into a new "
                         "--out")


def _check_same_model(run: Path, config: Config) -> None:
    """A resumed run must rebuild the model it saved (a preset's defaults may have changed).

    The saved config is read back with ``from_dict``, so a field the saved model.json lacks
    (added to the code after the run started; new fields default to the old behaviour)
    takes its default and matches when the rebuilt model has that default.
    """
    path = run / "model.json"
    if not path.is_file():
        return
    try:
        saved = json.loads(path.read_text())["config"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise TrainError(f"{path} is unreadable ({exc}); choose another --out") from exc
    with contextlib.suppress(SpecError, TypeError):  # a field since removed: compare as is
        saved = json.loads(json.dumps(type(config).from_dict(saved).to_dict()))
    mine = json.loads(json.dumps(config.to_dict()))  # as saved: tuples become lists
    differ = sorted(k for k in set(saved) | set(mine) if saved.get(k) != mine.get(k))
    if differ:
        sets = " ".join(f"--set net.{k}={_toml(saved.get(k))}" for k in differ)
        raise RunMismatchError(f"{run} holds a model built with other settings "
                               f"({', '.join(differ)}; the preset's defaults may have changed "
                               f"since): resume with {sets}, or choose another --out")


def _toml(value: Any) -> str:
    """A value as a TOML literal (what ``--set`` reads)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    return json.dumps(value, separators=(", ", ":"))


def train(cfg: TrainConfig, *, progress: bool = True, data: TrainData | None = None) -> Result:
    """Train one model; resumes when ``cfg.out`` holds an earlier run of the same config.

    Args:
        cfg: the resolved job config.
        progress: show a progress bar (stderr).
        data: preloaded data (tests); loaded from ``cfg.dataset`` otherwise.

    Under torchrun (``WORLD_SIZE`` > 1) every process calls this; they train one model with
    DistributedDataParallel and rank 0 writes the run (see :mod:`vpa.train.distributed`).

    Returns:
        The run's result.

    Raises:
        TrainError: bad config for this dataset, a conflicting run directory, non-finite loss.
        DatasetError: the dataset is missing or lacks what the model needs.
    """
    check_job(cfg)  # an unknown model, preset or model key fails before any data is read
    run = Path(cfg.out)
    if run.exists() and not run.is_dir():
        raise TrainError(f"{run} is a file, not a run directory; choose another --out")
    if run.exists() and any(run.iterdir()) and not (run / "config.json").is_file():
        raise TrainError(f"{run} exists and is not a vpa run (no config.json); choose another "
                         "--out")
    world = distributed.world_from_env()
    distributed.check_batch(cfg.batch_size, world)
    device = distributed.setup(_device(cfg.device), world)
    threads_before = torch.get_num_threads()
    try:
        resuming = (run / "config.json").is_file()
        distributed.barrier(world)  # every rank looked before rank 0 writes
        if resuming:
            _check_resume(run, cfg)
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        return _train(cfg, run, resuming, device, progress and world.is_main, data, world)
    finally:
        torch.set_num_threads(threads_before)
        distributed.teardown(world)


def _train(cfg: TrainConfig, run: Path, resuming: bool, device: torch.device, progress: bool,
           data: TrainData | None, world: World) -> Result:
    if data is None:
        if not world.is_main:  # rank 0 builds or updates the index first
            distributed.barrier(world)
        data = load_train_data(cfg.dataset, seed=cfg.seed, val_fraction=cfg.val_fraction)
        if world.is_main:
            distributed.barrier(world)
    torch.manual_seed(cfg.seed)  # model initialisation
    job = make_job(cfg, data, device)
    if world.distributed:
        job.model = distributed.shard_dropout(
            distributed.synchronise_batchnorm(job.model))
        job.ddp = distributed.wrap(job.model, device)
    optimizers = job.optimizers()
    start_epoch, step = 0, 0
    last = run / checkpoint.CKPT_DIR / checkpoint.LAST
    if resuming:
        _check_same_data(run, data)
        _check_same_model(run, job.model.config)  # type: ignore[arg-type]
    if resuming and last.is_file():
        payload = checkpoint.load(last, map_location=device)
        try:
            job.model.load_state_dict(payload["model"])
            for k, o in optimizers.items():
                o.load_state_dict(payload["optimizers"][k])
        except (RuntimeError, KeyError, ValueError) as exc:
            raise TrainError(f"{last} does not fit this job ({exc}); choose another --out") from exc
        start_epoch, step = int(payload["epoch"]) + 1, int(payload["step"])
    first_step = step
    main = world.is_main
    if main:
        _write_run_files(run, cfg, job, data)
    metrics = artifacts.MetricsLog(run / "metrics.parquet")
    t0 = time.perf_counter()
    wait = compute = 0.0
    final: dict[str, float] = {}
    for epoch in range(start_epoch, cfg.epochs):
        wait_e, compute_e, step = _epoch(job, optimizers, epoch, step, metrics, progress, cfg,
                                         world)
        wait += wait_e
        compute += compute_e
        gen = torch.Generator(device=device).manual_seed(cfg.seed * 7919 + epoch)
        final = job.evaluate(epoch, gen)  # every rank: it recalibrates BatchNorm (model state)
        for k, v in final.items():
            metrics.add(epoch, step, "val", k, v)
        if not main:
            continue
        picture = job.samples(epoch, gen)
        if picture is not None:
            artifacts.save_png(run / "samples" / f"epoch_{epoch:03d}.png", picture)
        if (epoch + 1) % cfg.checkpoint_every == 0 or epoch + 1 == cfg.epochs:
            checkpoint.save(last, model_name=cfg.registry_name, model=job.model,
                            optimizers=optimizers, epoch=epoch, step=step)
        metrics.flush()
        artifacts.plot_losses(metrics.frame(), run / "losses.png",
                              title=f"{cfg.model} ({run.name})")
    if start_epoch >= cfg.epochs:  # a finished run asked again: report what it reached
        final = _last_val(metrics)
    total = wait + compute
    result = Result(run_dir=str(run), model=str(cfg.model), epochs=cfg.epochs, steps=step,
                    seconds=time.perf_counter() - t0, final=final,
                    resumed_from_epoch=start_epoch, data_wait_share=wait / total if total else 0.0,
                    steps_per_s=(step - first_step) / total if total else 0.0)
    if main:
        _write_json(run / "result.json", result.to_dict())
    distributed.barrier(world)  # the run is whole before any rank returns
    return result


def _write_run_files(run: Path, cfg: TrainConfig, job: Job, data: TrainData) -> None:
    """config.json, model.json and provenance.json (rank 0)."""
    run.mkdir(parents=True, exist_ok=True)
    _write_json(run / "config.json", cfg.to_dict())
    _write_json(run / "model.json", {"name": cfg.registry_name,
                                     "config": job.model.config.to_dict()})  # type: ignore
    _write_json(run / "provenance.json", {
        "vpa_version": __version__, "seed": cfg.seed, "dataset": str(cfg.dataset),
        "index_hash": data.index_hash, "domain": data.domain,
        "train_episodes": data.episode_ids("train"), "val_episodes": data.episode_ids("val"),
        "samples": {"train": data.count(job.samples_kind, "train"),
                    "val": data.count(job.samples_kind, "val")},
        **job.provenance(),
    })


def _last_val(metrics: artifacts.MetricsLog) -> dict[str, float]:
    """The held-out figures of the last evaluated epoch."""
    cols = metrics.frame()
    epochs = [e for e, sp in zip(cols["epoch"], cols["split"], strict=True) if sp == "val"]
    if not epochs:
        return {}
    last = max(epochs)
    return {n: v for e, sp, n, v in zip(cols["epoch"], cols["split"], cols["name"],
                                        cols["value"], strict=True) if sp == "val" and e == last}


def _epoch(job: Job, optimizers: dict[str, torch.optim.Optimizer], epoch: int, step: int,
           metrics: artifacts.MetricsLog, progress: bool, cfg: TrainConfig, world: World
           ) -> tuple[float, float, int]:
    """One epoch; returns (seconds waiting for data, seconds computing, global step)."""
    torch.manual_seed(cfg.seed * 1_000_003 + epoch)  # dropout etc.: a function of the epoch
    gen = torch.Generator(device=job.device).manual_seed(cfg.seed * 1_000_033 + epoch)
    job.model.train()
    n = job.data.num_batches(job.samples_kind, "train", cfg.batch_size, cfg.max_steps_per_epoch)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=f"{cfg.model} epoch {epoch + 1}/{cfg.epochs}", unit="step",
                   leave=False)
    sums: dict[str, float] = {}
    count = 0
    wait = compute = 0.0
    it = job.batches("train", epoch, shard=world if world.distributed else None)
    while True:
        t0 = time.perf_counter()
        batch = next(it, None)
        t1 = time.perf_counter()
        if batch is None:
            break
        with noise_shard(world.rank, world.size):
            logged = distributed.mean_over_ranks(job.step(batch, optimizers, epoch, gen), world)
        t2 = time.perf_counter()
        wait += t1 - t0
        compute += t2 - t1
        bad = [k for k, v in logged.items() if not np.isfinite(v)]
        if bad:
            raise TrainError(f"non-finite {bad} at epoch {epoch} step {step}; lower --lr or "
                             "check the data (the last checkpoint is kept)")
        for k, v in logged.items():
            sums[k] = sums.get(k, 0.0) + v
        count += 1
        step += 1
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{logged.get('loss', logged.get('g_loss', 0.0)):.3f}")
    if bar is not None:
        bar.close()
    for k, v in sums.items():
        metrics.add(epoch, step, "train", k, v / max(count, 1))
    return wait, compute, step
