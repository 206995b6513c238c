"""One job per model: what data it needs, its optimisers, its step, its evaluation.

The trainer (``vpa/train/trainer.py``) is shared; a job only holds the per-model algorithm:
``step`` is the update (marked apart from the plumbing), ``evaluate`` the held-out figures the
issue asks for, ``samples`` a picture to look at.
"""

from __future__ import annotations

import itertools
from abc import ABC, abstractmethod
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from vpa import domains
from vpa.data.index import file_sha256
from vpa.errors import TrainError
from vpa.images import to_uint8 as images_to_uint8
from vpa.models import cigan as cigan_mod
from vpa.models import classifier as clf_mod
from vpa.models import inverse as inv_mod
from vpa.models import vae as vae_mod
from vpa.models.common import (
    ACTION,
    ACTION_CHOICE,
    CONTEXT,
    GEN_NEXT_OBS,
    GEN_OBS,
    NEXT_OBS,
    OBS,
    standard_normal,
)
from vpa.models.registry import make_config, make_model
from vpa.train import symmetries
from vpa.train.batches import TrainData
from vpa.train.config import CiganImages, Symmetry, TrainConfig


class Job(ABC):
    """A model's training recipe."""

    name: str
    #: the job's own name when it is not the model's (``tracker`` trains an ``inverse``)
    job: str = ""
    #: which sample set the job trains on: ``pairs`` (all streams) or ``labelled``
    samples_kind: str = "pairs"

    def __init__(self, cfg: TrainConfig, data: TrainData, device: torch.device) -> None:
        self.cfg = cfg
        self.data = data
        self.device = device
        self.check_data()
        overrides = self.default_overrides()
        overrides.update(cfg.net.to_dict())
        self.model: nn.Module = make_model(self.name, cfg.preset, **overrides).to(device)
        #: the model under DistributedDataParallel when training on several processes
        self.ddp: nn.Module | None = None

    def check_data(self) -> None:  # noqa: B027 - optional hook
        """Raise TrainError when the dataset lacks what the model needs."""

    def default_overrides(self) -> dict[str, Any]:
        """Model config fields filled in from the dataset and its domain's profile."""
        return {"channels": self.data.channels, **self.domain_net()}

    def domain_net(self, *, context: bool = False) -> dict[str, Any]:
        """The model config fields the dataset's domain asks for (none for an unknown one)."""
        p = domains.find(self.data.domain)
        return p.net_defaults(self.name, context=context) if p is not None else {}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """The job's optimisers by name."""
        return {"main": self._adam(self.model.parameters())}

    def _adam(self, params: Iterator[nn.Parameter]) -> torch.optim.Optimizer:
        return torch.optim.Adam(params, lr=self.cfg.lr, betas=(self.cfg.beta1, self.cfg.beta2))

    def batches(self, split: str, epoch: int, shard: Any = None) -> Iterator[dict[str, Tensor]]:
        """Batches of one epoch of ``split``, in an order fixed by (seed, epoch).

        ``shard``: a :class:`vpa.train.distributed.World`; this rank's share of each batch.
        """
        rng = np.random.default_rng([self.cfg.seed, epoch, 0 if split == "train" else 1])
        cap = self.cfg.max_steps_per_epoch if split == "train" else 0
        yield from self.data.batches(self.samples_kind, split, self.cfg.batch_size, rng,
                                     max_batches=cap, device=self.device,
                                     context=self.needs_context, shard=shard)

    def losses(self, fn: Any, batch: dict[str, Tensor], **kw: Any) -> Any:
        """``fn(model, batch, **kw)``, through DistributedDataParallel when there is one."""
        return fn(self.model, batch, **kw) if self.ddp is None else self.ddp(fn, batch, **kw)

    @property
    def needs_context(self) -> bool:
        """Whether the job reads context images (default: no)."""
        return False

    @abstractmethod
    def step(self, batch: dict[str, Tensor], opt: dict[str, torch.optim.Optimizer], epoch: int,
             gen: torch.Generator) -> dict[str, float]:
        """One optimisation step; returns logged scalars."""

    def evaluate(self, epoch: int, gen: torch.Generator) -> dict[str, float]:
        """Held-out figures (default: mean of the main loss over the validation split)."""
        return {}

    def samples(self, epoch: int, gen: torch.Generator) -> np.ndarray | None:
        """A uint8 (H, W, 3) picture of what the model does now, or None."""
        return None

    def provenance(self) -> dict[str, Any]:
        """What else the run was made from, for ``provenance.json`` (default: nothing)."""
        return {}


def _single_step(job: Job, loss_fn: Any, batch: dict[str, Tensor],
                 opt: torch.optim.Optimizer, **kw: Any) -> dict[str, float]:
    out = job.losses(loss_fn, batch, **kw)
    opt.zero_grad(set_to_none=True)
    out["loss"].backward()
    opt.step()
    return {k: float(v.detach()) for k, v in out.items()}


def to_uint8(images: Tensor) -> np.ndarray:
    """(B, C, H, W) in [-1, 1] → (B, H, W, 3) uint8."""
    x = images_to_uint8(images)
    return np.repeat(x, 3, axis=3) if x.shape[3] == 1 else x


def grid(rows: list[np.ndarray], pad: int = 2) -> np.ndarray:
    """Tile rows of (N, H, W, 3) images into one picture."""
    n = max(r.shape[0] for r in rows)
    h, w = rows[0].shape[1:3]
    out = np.full((len(rows) * (h + pad) + pad, n * (w + pad) + pad, 3), 255, np.uint8)
    for i, r in enumerate(rows):
        for j in range(r.shape[0]):
            y, x = pad + i * (h + pad), pad + j * (w + pad)
            out[y:y + h, x:x + w] = r[j]
    return out


# --- CIGAN / C3IGAN --------------------------------------------------------------------------
RECALIBRATION_BATCHES = 16
"""Training batches whose real frames set G's and Q's BatchNorm statistics after each epoch."""


class CiganJob(Job):
    """Causal InfoGAN on observation pairs from every stream."""

    name = "cigan"

    def check_data(self) -> None:
        if not self.cfg.net.to_dict().get("context", self.data.context_varies):
            return
        if not self.data.has_context:
            raise TrainError(f"{self.cfg.dataset}: C3IGAN (context=true) needs context images "
                             "(/observation/context) and this dataset has none; record a domain "
                             "with obstacles or train without context")
        missing = self.data.episodes_without_context
        if missing:
            raise TrainError(f"{self.cfg.dataset}: C3IGAN needs a context image in every "
                             f"episode; {len(missing)} have none, e.g. {missing[0]!r}; move "
                             "them to another dataset or train with --set net.context=false")

    @property
    def needs_context(self) -> bool:
        """C3IGAN reads the context images."""
        return bool(self.model.config.context)  # type: ignore[union-attr]

    def default_overrides(self) -> dict[str, Any]:
        # C3IGAN when the obstacles change between episodes (rope-moving, random walls).
        context = bool(self.cfg.net.to_dict().get("context", self.data.context_varies))
        return {"channels": self.data.channels, "context": self.data.context_varies,
                **self.domain_net(context=context)}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        m = self.model
        assert isinstance(m, cigan_mod.CIGAN)
        return {"d": self._adam(m.discriminator_parameters()),
                "g": self._adam(m.generator_parameters())}

    def step(self, batch: dict[str, Tensor], opt: dict[str, torch.optim.Optimizer], epoch: int,
             gen: torch.Generator) -> dict[str, float]:
        # --- algorithm: one D update on real vs generated pairs, then one G/Q/T update ----
        d = self.losses(cigan_mod.d_loss, batch, epoch=epoch, generator=gen)
        opt["d"].zero_grad(set_to_none=True)
        d["loss"].backward()
        opt["d"].step()
        g = self.losses(cigan_mod.g_loss, batch, epoch=epoch, generator=gen)
        opt["g"].zero_grad(set_to_none=True)
        g["loss"].backward()
        opt["g"].step()
        # --- plumbing ---------------------------------------------------------------------
        out = {f"d_{k}" if not k.startswith("d_") else k: float(v.detach()) for k, v in d.items()}
        out.update({f"g_{k}": float(v.detach()) for k, v in g.items()})
        return out

    def recalibrate(self, epoch: int, gen: torch.Generator) -> int:
        """Re-estimate the model's BatchNorm statistics on the first
        :data:`RECALIBRATION_BATCHES` training batches of ``epoch``; returns the pairs."""
        assert isinstance(self.model, cigan_mod.CIGAN)
        batches = itertools.islice(self.batches("train", epoch), RECALIBRATION_BATCHES)
        return cigan_mod.recalibrate_batchnorm(self.model, batches, generator=gen)

    @torch.no_grad()
    def evaluate(self, epoch: int, gen: torch.Generator) -> dict[str, float]:
        """Q(s|o) round trip: |s − Q(G(s))| on prior samples, and Q on real held-out pairs."""
        m = self.model
        assert isinstance(m, cigan_mod.CIGAN)
        # Eval mode (planning, the figures below, the checkpoint saved next) needs running
        # statistics taken where planning decodes: see cigan.recalibrate_batchnorm.
        self.recalibrate(epoch, gen)
        errs, real_steps = [], []
        for batch in self.batches("val", epoch):
            n = batch[OBS].shape[0]
            s = m.sample_prior(n, generator=gen)
            s2 = m.sample_next(s, 1, generator=gen)[:, 0]
            ctx = batch.get(CONTEXT) if m.config.context else None
            o, _ = m.generate(s, s2, context=ctx, generator=gen)
            errs.append((m.encode_q(o) - s).norm(dim=1))
            # distance in latent space of real one-step pairs (the planner's step size)
            real_steps.append((m.encode_q(batch[NEXT_OBS]) - m.encode_q(batch[OBS])).norm(dim=1))
            if len(errs) >= 8:
                break
        m.train()
        if not errs:
            return {}
        e = torch.cat(errs)
        r = torch.cat(real_steps)
        return {"q_roundtrip_l2": float(e.mean()), "prior_norm": float(np.sqrt(m.config.s_dim)),
                "real_step_latent_l2": float(r.mean())}

    @torch.no_grad()
    def samples(self, epoch: int, gen: torch.Generator) -> np.ndarray | None:
        m = self.model
        assert isinstance(m, cigan_mod.CIGAN)
        m.eval()
        fixed = torch.Generator(device=self.device).manual_seed(self.cfg.seed)
        n = 8
        s = m.sample_prior(n, generator=fixed)
        s2 = m.sample_next(s, 1, generator=fixed)[:, 0]
        ctx = None
        if m.config.context:
            val = next(iter(self.batches("val", 0)), None) or next(iter(self.batches("train", 0)))
            ctx = val[CONTEXT][:1].expand(n, -1, -1, -1)
        o, o2 = m.generate(s, s2, context=ctx, generator=fixed)
        m.train()
        return grid([to_uint8(o), to_uint8(o2)])


class _WithCigan(Job):
    """A job that may read a trained CIGAN run (``--cigan``): the classifier's generated
    negatives, the inverse model's imagined targets."""

    def __init__(self, cfg: TrainConfig, data: TrainData, device: torch.device) -> None:
        super().__init__(cfg, data, device)
        self.generator_model: cigan_mod.CIGAN | None = None
        self.generator_sha256 = ""
        if not cfg.cigan_model:
            return
        from vpa.train.checkpoint import checkpoint_path, load_model

        g = load_model(cfg.cigan_model, map_location=device)
        if not isinstance(g, cigan_mod.CIGAN):
            raise TrainError(f"{cfg.cigan_model}: not a CIGAN run (--cigan wants the run "
                             "directory of `vpa train cigan ...`)")
        if g.config.channels != data.channels:
            raise TrainError(f"{cfg.cigan_model}: a CIGAN of {g.config.channels}-channel "
                             f"images; {cfg.dataset} has {data.channels} channels")
        if g.config.context and not data.has_context:
            raise TrainError(f"{cfg.cigan_model}: a C3IGAN needs context images and "
                             f"{cfg.dataset} has none")
        self.generator_model = g.eval()
        self.generator_sha256 = file_sha256(checkpoint_path(cfg.cigan_model))

    @property
    def needs_context(self) -> bool:
        """A C3IGAN draws onto the batch's context images."""
        return self.generator_model is not None and bool(self.generator_model.config.context)

    def provenance(self) -> dict[str, Any]:
        """The CIGAN checkpoint read (path and sha256), if any."""
        if self.generator_model is None:
            return {}
        return {"cigan_model": self.cfg.cigan_model,
                "cigan_checkpoint_sha256": self.generator_sha256}


# --- inverse model ---------------------------------------------------------------------------
GENERATED_TARGET_SHARE = 0.5
"""With ``--cigan``: the share of each inverse-model batch whose target is imagined."""


class InverseJob(_WithCigan):
    """M(o, o′) → u on labelled transitions only.

    With ``--cigan`` (ours, not in the paper), in :data:`GENERATED_TARGET_SHARE` of each
    batch's rows the target o′ is replaced by the CIGAN's image of it, G(z, Q(o′), Q(o′)), so
    that the model also learns to act toward the kind of image a plan shows (the current
    observation o stays real, as in execution). With ``cigan_images="both"`` the current
    observation of those rows becomes G(z, Q(o), Q(o)) too, with the same z: the pair the
    tracker compares with ``ActConfig.reconstruct_observation``. Held-out figures are on real
    pairs, and with ``--cigan`` also on the same pairs as the CIGAN draws them
    (``imagined_*``).
    """

    name = "inverse"
    samples_kind = "labelled"

    def _with_imagined_targets(self, batch: dict[str, Tensor], gen: torch.Generator,
                               share: float = GENERATED_TARGET_SHARE) -> dict[str, Tensor]:
        g = self.generator_model
        if g is None:
            return batch
        target = batch[NEXT_OBS]
        both = self.cfg.cigan_images is CiganImages.BOTH
        with torch.no_grad():
            ctx = batch.get(CONTEXT) if g.config.context else None
            n = target.shape[0]
            z = standard_normal((n, g.config.z_dim), target, gen)
            s = g.encode_q(torch.cat([batch[OBS], target]) if both else target)
            cc = None if ctx is None else (torch.cat([ctx, ctx]) if both else ctx)
            imagined, _ = g.generate(s, s, torch.cat([z, z]) if both else z, cc)
            pick = torch.rand(n, generator=gen, device=target.device)
            pick = (pick < share).view(-1, 1, 1, 1)
        out = {**batch, NEXT_OBS: torch.where(pick, imagined[-n:], target)}
        if both:
            out[OBS] = torch.where(pick, imagined[:n], batch[OBS])
        return out

    def provenance(self) -> dict[str, Any]:
        """The CIGAN checkpoint read, if any, and the symmetries used (``domain`` resolved)."""
        return {**super().provenance(), "symmetries": self.symmetry.value}

    def check_data(self) -> None:
        if not self.data.has_labelled:
            raise TrainError(f"{self.cfg.dataset}: the inverse model needs labelled episodes "
                             "(observations with actions) and this dataset has none; record "
                             "with a random-poke spec or convert a bag with --action-topic")
        if self.symmetry == Symmetry.D4:
            d = self.data
            problem = symmetries.layout_problem(d.domain, d.action_names,
                                                [float(v) for v in d.action_low],
                                                [float(v) for v in d.action_high])
            if problem:
                raise TrainError(f"{self.cfg.dataset}: {problem}; train without --symmetries")

    @property
    def symmetry(self) -> Symmetry:
        """The augmentation used: ``cfg.symmetries``, ``domain`` read from the profile of the
        dataset's domain (none for a domain vpa does not know)."""
        if self.cfg.symmetries is not Symmetry.DOMAIN:
            return self.cfg.symmetries
        p = domains.find(self.data.domain)
        return Symmetry(p.symmetries) if p is not None else Symmetry.NONE

    def _with_symmetries(self, batch: dict[str, Tensor], gen: torch.Generator
                         ) -> dict[str, Tensor]:
        if self.symmetry is not Symmetry.D4:
            return batch
        pairs = symmetries.xy_pairs(self.data.action_names)
        assert pairs is not None  # check_data
        (o, o2), action = symmetries.apply_d4([batch[OBS], batch[NEXT_OBS]], batch[ACTION],
                                              pairs, gen)
        return {**batch, OBS: o, NEXT_OBS: o2, ACTION: action}

    def default_overrides(self) -> dict[str, Any]:
        low, high = self.data.action_low, self.data.action_high
        out: dict[str, Any] = {"channels": self.data.channels,  # plain floats, not numpy
                               "action_low": tuple(float(v) for v in low),
                               "action_high": tuple(float(v) for v in high)}
        n = len(low)
        out["head_dims"] = (2, 2) if n == 4 else (n,)
        out["n_choices"] = self.data.n_choices
        return out

    def step(self, batch: dict[str, Tensor], opt: dict[str, torch.optim.Optimizer], epoch: int,
             gen: torch.Generator) -> dict[str, float]:
        batch = self._with_symmetries(self._with_imagined_targets(batch, gen), gen)
        return _single_step(self, inv_mod.losses, batch, opt["main"])

    @torch.no_grad()
    def evaluate(self, epoch: int, gen: torch.Generator) -> dict[str, float]:
        """Held-out action error (env units) against predicting the training mean action.

        With ``--cigan`` also ``imagined_action_rmse`` (and ``imagined_choice_accuracy``): the
        same pairs with the CIGAN's images in every row, as the model meets them in a plan
        (drawn with a generator of their own, so training draws the same either way).
        """
        m = self.model
        assert isinstance(m, inv_mod.InverseModel)
        m.eval()
        kinds = ("", "imagined_") if self.generator_model is not None else ("",)
        se = dict.fromkeys(kinds, 0.0)
        correct = dict.fromkeys(kinds, 0)
        se_mean, n = 0.0, 0
        mean = torch.as_tensor(self.data.action_mean, dtype=torch.float32, device=self.device)
        draws = torch.Generator(device=self.device).manual_seed(self.cfg.seed * 1_000_003 + epoch)
        for real in self.batches("val", epoch):
            a = real[ACTION]
            for kind in kinds:
                batch = self._with_imagined_targets(real, draws, share=1.0) if kind else real
                out = m(batch[OBS], batch[NEXT_OBS])
                se[kind] += float(((out.action - a) ** 2).sum())
                if out.choice_logits is not None and ACTION_CHOICE in batch:
                    correct[kind] += int((out.choice_logits.argmax(1)
                                          == batch[ACTION_CHOICE]).sum())
            se_mean += float(((mean - a) ** 2).sum())
            n += a.shape[0]
        m.train()
        if n == 0:
            return {}
        dims = mean.shape[0]
        res = {"action_rmse": (se[""] / (n * dims)) ** 0.5,
               "mean_action_rmse": (se_mean / (n * dims)) ** 0.5}
        if self.data.n_choices:
            res["choice_accuracy"] = correct[""] / n
        for kind in kinds[1:]:
            res[f"{kind}action_rmse"] = (se[kind] / (n * dims)) ** 0.5
            if self.data.n_choices:
                res[f"{kind}choice_accuracy"] = correct[kind] / n
        return res


# --- transition classifier -------------------------------------------------------------------
class ClassifierJob(_WithCigan):
    """c(o, o′): real one-step pairs (perturbed) vs random and generated pairs."""

    name = "classifier"

    def _generate(self, batch: dict[str, Tensor], gen: torch.Generator) -> tuple[Tensor, Tensor]:
        g = self.generator_model
        assert g is not None
        n = batch[OBS].shape[0]
        s = g.sample_prior(n, generator=gen)
        s2 = g.sample_next(s, 1, generator=gen)[:, 0]
        ctx = batch.get(CONTEXT) if g.config.context else None
        return g.generate(s, s2, context=ctx, generator=gen)

    def _with_generated(self, batch: dict[str, Tensor], gen: torch.Generator) -> dict[str, Tensor]:
        if self.generator_model is None:
            return batch
        with torch.no_grad():
            o, o2 = self._generate(batch, gen)
        return {**batch, GEN_OBS: o, GEN_NEXT_OBS: o2}

    def step(self, batch: dict[str, Tensor], opt: dict[str, torch.optim.Optimizer], epoch: int,
             gen: torch.Generator) -> dict[str, float]:
        return _single_step(self, clf_mod.losses, self._with_generated(batch, gen),
                            opt["main"], generator=gen)

    @torch.no_grad()
    def evaluate(self, epoch: int, gen: torch.Generator) -> dict[str, float]:
        """Held-out accuracy on the validation episodes.

        Real one-step pairs (``tpr``) and shuffled pairs (``tnr``) are perturbed as in
        training, so that only the pairing tells them apart; generated pairs (``tnr_generated``,
        with a CIGAN) are scored as drawn, as the planner scores them. ``accuracy`` weighs
        positives and negatives equally (negative kinds equally among themselves);
        ``tpr_clean`` is the rate on unperturbed real pairs.
        """
        m = self.model
        assert isinstance(m, clf_mod.TransitionClassifier)
        c = m.config
        m.eval()
        tp = tp_clean = tn = tn_gen = n = 0
        for batch in self.batches("val", epoch):
            o, o2 = batch[OBS], batch[NEXT_OBS]
            if o.shape[0] < 2:
                continue
            neg = clf_mod.shuffled_pairs(o, o2, generator=gen)
            pos = clf_mod.perturb_pairs(o, o2, max_shift_px=c.max_shift_px,
                                        noise_std=c.noise_std, generator=gen)
            neg = clf_mod.perturb_pairs(*neg, max_shift_px=c.max_shift_px,
                                        noise_std=c.noise_std, generator=gen)
            tp += int((m.prob(*pos) > 0.5).sum())
            tp_clean += int((m.prob(o, o2) > 0.5).sum())
            tn += int((m.prob(*neg) <= 0.5).sum())
            if self.generator_model is not None:
                tn_gen += int((m.prob(*self._generate(batch, gen)) <= 0.5).sum())
            n += o.shape[0]
        m.train()
        if not n:
            return {}
        out = {"tpr": tp / n, "tnr": tn / n, "tpr_clean": tp_clean / n}
        if self.generator_model is not None:
            out["tnr_generated"] = tn_gen / n
            out["accuracy"] = 0.5 * out["tpr"] + 0.25 * (out["tnr"] + out["tnr_generated"])
        else:
            out["accuracy"] = 0.5 * (out["tpr"] + out["tnr"])
        return out


# --- VAE -------------------------------------------------------------------------------------
class VaeJob(Job):
    """VAE on every frame (the batch-RL baseline's image embedding)."""

    name = "vae"

    def step(self, batch: dict[str, Tensor], opt: dict[str, torch.optim.Optimizer], epoch: int,
             gen: torch.Generator) -> dict[str, float]:
        return _single_step(self, vae_mod.losses, batch, opt["main"], generator=gen)

    @torch.no_grad()
    def evaluate(self, epoch: int, gen: torch.Generator) -> dict[str, float]:
        m = self.model
        assert isinstance(m, vae_mod.VAE)
        m.eval()
        se, n = 0.0, 0
        for batch in self.batches("val", epoch):
            recon = m.decode(m.embed(batch[OBS]))
            se += float(((recon - batch[OBS]) ** 2).mean(dim=(1, 2, 3)).sum())
            n += batch[OBS].shape[0]
        m.train()
        return {"recon_mse": se / n} if n else {}

    @torch.no_grad()
    def samples(self, epoch: int, gen: torch.Generator) -> np.ndarray | None:
        m = self.model
        assert isinstance(m, vae_mod.VAE)
        batch = next(iter(self.batches("val", 0)), None) or next(iter(self.batches("train", 0)))
        m.eval()
        o = batch[OBS][:8]
        recon = m.decode(m.embed(o))
        m.train()
        return grid([to_uint8(o), to_uint8(recon)])


class TrackerJob(InverseJob):
    """The plan tracker: the inverse model on the CIGAN's image pairs (``cigan_images=both``)
    with its domain's symmetries (:data:`vpa.train.config.MODEL_SCHEDULES`)."""

    job = "tracker"


JOBS: dict[str, type[Job]] = {j.job or j.name: j for j in (CiganJob, InverseJob, ClassifierJob,
                                                           VaeJob, TrackerJob)}


def check_job(cfg: TrainConfig) -> None:
    """Check what can be checked without data: the model, its preset, its config keys.

    Raises:
        TrainError: not a trainable model.
        ModelError: the model has no such preset, or an override is not one of its keys.
    """
    if cfg.model not in JOBS:
        raise TrainError(f"cannot train {cfg.model!r}; trainable models are {sorted(JOBS)} "
                         "(the Q-network is fitted per goal by the batch-RL baseline)")
    make_config(cfg.registry_name, cfg.preset)  # preset name check with the model's message


def make_job(cfg: TrainConfig, data: TrainData, device: torch.device) -> Job:
    """The job of ``cfg.model``.

    Raises:
        TrainError: unknown model or the dataset lacks what it needs.
        ModelError: unknown preset or model config key, or an invalid value.
    """
    check_job(cfg)
    return JOBS[cfg.model](cfg, data, device)
