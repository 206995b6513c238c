"""The main job, ``vpa demo``: block-wall from recording to a results table, end to end.

    record (both streams) → build the index → train small CIGAN, inverse model, classifier,
    and an inverse model on the CIGAN's image pairs → evaluate VPA (interpolated and graph
    plans, with and without the final approach) vs the inverse-only baseline on the
    block-wall suite → report → .rrd

VPA tracks its imagined waypoints with the inverse model trained on the CIGAN's images of
real pairs (``cigan_images="both"``), from the CIGAN's image of each observation
(``reconstruct_observation``); the final approach and the inverse-only baseline act toward
the real goal image with the plain inverse model (the paper's baseline). Ours, not in the
paper: on the 12k-step models it took block-wall ``vpa+graph+final`` from 65% to 90%+ and
two-block from 20% to 80% (session 5 note).

Every stage is a projection of what the stage before wrote, and each is reused when it is
already there (recorded episodes are counted by spec hash, a finished training run is not
retrained, executions already logged are skipped), so a second run takes seconds.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from vpa.act.config import ActConfig
from vpa.errors import RunMismatchError, SpecError

DEMO_RUNS = Path("runs") / "demo-block-wall"


@dataclass(frozen=True)
class DemoConfig:
    """What ``vpa demo`` does.

    Attributes:
        dataset: the dataset folder (recorded into; reused).
        runs: the folder of the trained models, the evaluation and the replay.
        labelled: random-poke episodes (20 steps each) — the inverse model's data.
        observation: human episodes (20 steps each) — observation-only data for the CIGAN.
        epochs_cigan / epochs_inverse / epochs_classifier: training epochs (``small`` preset
            models; the schedule is cut short so the whole demo stays within minutes); the
            plan tracker (the inverse model on the CIGAN's images) trains ``epochs_inverse``.
        tasks: block-wall suite tasks evaluated (the suite has 20).
        replay_tasks: executions of this many tasks go into the ``.rrd``.
        threads: torch CPU threads (0: torch's default).
        seed: seeds training and planning.
        preset: model preset (``small``; ``debug`` for tests).
    """

    dataset: str = "datasets/demo-block-wall"
    runs: str = str(DEMO_RUNS)
    labelled: int = 100
    observation: int = 200
    epochs_cigan: int = 8
    epochs_inverse: int = 12
    epochs_classifier: int = 1
    cigan_steps_per_epoch: int = 150
    tasks: int = 20
    replay_tasks: int = 3
    threads: int = 0
    seed: int = 0
    preset: str = "small"


def _say(msg: str) -> None:
    print(f"[demo] {msg}", file=sys.stderr, flush=True)


def _finished_as(run: Path, config: dict[str, Any], epochs: int) -> bool:
    """Whether ``run`` finished ``epochs`` epochs with this config (threads aside)."""
    try:
        done = json.loads((run / "result.json").read_text())
        saved = json.loads((run / "config.json").read_text())
    except (OSError, ValueError):
        return False
    mine = json.loads(json.dumps(config))  # as saved: tuples become lists
    same = all(saved.get(k) == v for k, v in mine.items() if k not in ("threads", "device"))
    return bool(same and done.get("epochs") == epochs)


def _train(model: str, cfg: DemoConfig, epochs: int, name: str = "", **extra: Any) -> Path:
    """Train (or reuse) one model into ``runs/<name or model>``; returns its run directory."""
    from vpa.train import resolve, train

    model_name = model
    model = name or model  # what the messages call it
    out = Path(cfg.runs) / model
    job = resolve(model_name, cfg.dataset, str(out), cfg.preset, epochs=epochs, seed=cfg.seed,
                  threads=cfg.threads or None, **extra)
    if _finished_as(out, job.to_dict(), epochs):
        _say(f"{model}: reusing {out}")
        return out
    # Anything else goes through train(): it resumes a shorter run of the same settings and
    # refuses, in one line, a run of other settings (e.g. an older demo's).
    _say(f"training {model} ({epochs} epochs, {cfg.preset} preset) → {out}")
    earlier = (out / "config.json").is_file()
    try:
        result = train(job)
    except RunMismatchError as exc:
        if not earlier:
            raise
        raise RunMismatchError(f"{out} holds an earlier demo's {model}, trained with other "
                               f"settings; delete {out} to train it again") from exc
    figures = ", ".join(f"{k}={v:.3g}" for k, v in result.final.items())
    _say(f"{model}: {result.steps} steps in {result.seconds:.0f} s; held-out {figures}")
    return out


def run_demo(cfg: DemoConfig) -> dict[str, Any]:
    """Run the demo; returns its summary (the report's tables and where everything is).

    Raises:
        VpaError: any stage failed (its own one-line error).
    """
    from vpa.evaluate.run import EvalConfig, evaluate
    from vpa.record.demo_dataset import demo_dataset
    from vpa.replay import ReplayConfig, replay

    t0 = time.perf_counter()
    runs = Path(cfg.runs)
    runs.mkdir(parents=True, exist_ok=True)
    _say(f"recording {cfg.labelled} labelled + {cfg.observation} observation block-wall "
         f"episodes into {cfg.dataset} (reused when present)")
    data = demo_dataset(cfg.dataset, labelled=cfg.labelled, observation=cfg.observation,
                        steps=20, workers=2)
    _say(f"dataset: {data.transitions} transitions")
    # Batch 32 for more updates in the CPU's few minutes; the small preset itself compresses
    # the instance-noise and information-weight schedules (vpa.models.cigan.PRESETS).
    cigan = _train("cigan", cfg, cfg.epochs_cigan, batch_size=32,
                   max_steps_per_epoch=cfg.cigan_steps_per_epoch)
    inverse = _train("inverse", cfg, cfg.epochs_inverse)
    # The paper's classifier: real one-step pairs against random real pairs. Generated pairs
    # as extra negatives (--cigan) teach it to reject everything generated: it scored the
    # planner's pairs ~0.0002, so A* pruning at 0.5 cut every expansion (session 2 note).
    classifier = _train("classifier", cfg, cfg.epochs_classifier, max_steps_per_epoch=150)
    # vpa+final: the same plans, then the steps left act toward the real goal image (not in
    # the paper; two-block 24% -> 50% with the 12k-step models, session 3 note). vpa+graph:
    # the latent path found over the encodings of the recorded frames (vpa.plan.graph; not in
    # the paper; block-wall 5% -> 55% with the 12k-step model, session 4 note).
    # The plan tracker: the inverse model on the CIGAN's images of real pairs (both images,
    # one z per row), tracking from G's image of each observation (not in the paper; the
    # plain inverse model compares a sharp observation with a blurred waypoint, and pushed
    # the block toward the waypoint in 53% of steps, session 5 note). Each of its training
    # pairs is also turned or mirrored by one of the square's 8 symmetries (--symmetries d4,
    # ours; two-block validation 82% -> 90% with the graph's frame check, session 6 note).
    tracker = _train("inverse", cfg, cfg.epochs_inverse, name="tracker",
                     cigan_model=str(cigan), cigan_images="both", symmetries="d4")
    methods = ("vpa", "vpa+final", "vpa+graph", "vpa+graph+final", "inverse-only")
    _say(f"evaluating {', '.join(methods)} on {cfg.tasks} block-wall tasks (VPA tracks with "
         f"{tracker.name}, inverse-only and the final approach act with {inverse.name})")
    eval_cfg = EvalConfig(suite="block-wall", methods=methods, out=str(runs / "eval"),
                          cigan=str(cigan), inverse=str(tracker), goal_inverse=str(inverse),
                          classifier=str(classifier), tasks=cfg.tasks, seed=cfg.seed,
                          threads=cfg.threads,
                          act=ActConfig.from_dict({"reconstruct_observation": True}))
    try:
        result = evaluate(eval_cfg)
    except SpecError as exc:
        if "another config" not in str(exc):
            raise
        raise SpecError(f"{runs / 'eval'} holds an earlier demo's evaluation, run with other "
                        f"settings; delete {runs / 'eval'} to evaluate again") from exc
    from vpa.evaluate.report import executions_folder
    from vpa.log.dataset import list_episodes

    wanted = tuple(f"block-wall-{i:03d}-" for i in range(cfg.replay_tasks))
    picked = [p for p in list_episodes(executions_folder(runs / "eval"))
              if p.name.startswith(wanted)]
    rrd = runs / "executions.rrd"
    if picked:
        replay(ReplayConfig(paths=tuple(picked), save=rrd, name="vpa demo: block-wall"))
    summary = {"dataset": data.to_dict(),
               "models": {"cigan": str(cigan), "inverse": str(inverse), "tracker": str(tracker),
                          "classifier": str(classifier)},
               "report": {k: str(v) for k, v in result.paths.items()},
               "markdown": result.report.markdown(), "rrd": str(rrd) if picked else "",
               "seconds": round(time.perf_counter() - t0, 1), "config": asdict(cfg)}
    return summary
