"""The batch-RL baseline: fitted Q-iteration over the labelled transitions (paper, V-A).

    variant = BatchRLVariant.parse("batch-rl:positions,real-r,2k")
    data = load_labelled("datasets/two-block", variant)       # once per dataset and variant
    fq = fit_q(data, Goal(goal_state), FQIConfig.preset("small"))     # one goal
    action, choice, q = fq.act(state)                                 # greedy
    result = run_batch_rl(task, data, "runs/x/executions")            # fit, act, log

The paper's recipe: fitted Q-iteration (Riedmiller 2005; one epoch of DQN with the data as
the replay buffer), continuous actions with the Bellman max taken over uniformly sampled
actions (QT-Opt), the Q network retrained for each evaluation goal. Variants (Table I):

- state: ``positions`` (the true block positions, the dataset's ``state_*`` columns) or
  ``image`` (the mean of a VAE trained on all observations, applied to the frames);
- reward: ``real-r`` (minus the true distance of s' to the goal, from the true state) or
  ``embedded-r`` (minus the distance of the embedded s' to the embedded goal image);
- data: the first ``max_transitions`` labelled transitions in a seeded random order
  (``2k``, ``30k``; ``all``).

The schedule: ``iterations`` fitted-Q iterations, each ``steps_per_iteration`` Adam steps on
batches drawn from the data against the frozen previous iterate Q_k (DQN with the data as
its replay buffer and a target network updated every ``steps_per_iteration`` steps). The
network sees standardised states and goals and actions scaled to [-1, 1]; the rewards of
each goal are divided by their mean magnitude (the greedy policy is invariant to both). The
policy is greedy: the best of ``n_act_samples`` uniformly sampled actions (and choices).
"""

from __future__ import annotations

import copy
import dataclasses
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from vpa import domains
from vpa.act.execution_log import ExecutionLog
from vpa.act.loop import ExecutionResult
from vpa.act.task import Task, make_task_env
from vpa.baselines.config import FQIConfig as FQIConfig  # re-exported
from vpa.constants import STREAM_LABELLED
from vpa.errors import ModelError, SpecError
from vpa.images import to_tensor
from vpa.models import qnet
from vpa.models.common import ACTION, ACTION_CHOICE, GOAL, NEXT_STATE, REWARD, STATE, TARGET
from vpa.models.registry import make_config
from vpa.models.vae import VAE

DEFAULT_FQI = FQIConfig()
"""The ``small`` schedule, the default of :func:`fit_q` and :func:`run_batch_rl`."""

METHOD_PREFIX = "batch-rl"
STATE_KINDS = ("positions", "image")
REWARD_KINDS = ("real-r", "embedded-r")
CHOICE_NAME = "block"  # two-block: which block; the discrete action part


# --- the variant ----------------------------------------------------------------------------
def _count_text(n: int) -> str:
    if n == 0:
        return "all"
    return f"{n // 1000}k" if n % 1000 == 0 else str(n)


def _parse_count(text: str) -> int | None:
    if text == "all":
        return 0
    m = re.fullmatch(r"(\d+)(k?)", text)
    if not m:
        return None
    return int(m[1]) * (1000 if m[2] else 1)


@dataclass(frozen=True)
class BatchRLVariant:
    """One row of Table I: the state space, the reward and the amount of labelled data.

    Attributes:
        state: ``positions`` or ``image``.
        reward: ``real-r`` or ``embedded-r``.
        max_transitions: labelled transitions used (0: all of them).
    """

    state: str = "positions"
    reward: str = "real-r"
    max_transitions: int = 2000

    def __post_init__(self) -> None:
        problems = []
        if self.state not in STATE_KINDS:
            problems.append(f"state {self.state!r} is not one of {STATE_KINDS}")
        if self.reward not in REWARD_KINDS:
            problems.append(f"reward {self.reward!r} is not one of {REWARD_KINDS}")
        if self.max_transitions < 0:
            problems.append(f"max_transitions must be >= 0 (0: all), got {self.max_transitions}")
        if problems:
            raise SpecError(f"batch-rl variant: {'; '.join(problems)}")

    @property
    def name(self) -> str:
        """The method name, e.g. ``batch-rl:positions,real-r,2k``."""
        return f"{METHOD_PREFIX}:{self.state},{self.reward},{_count_text(self.max_transitions)}"

    @property
    def title(self) -> str:
        """The paper's name of the row, e.g. ``Batch RL (positions, real r, 2k)``."""
        reward = "real r" if self.reward == "real-r" else "embedded r"
        return f"Batch RL ({self.state}, {reward}, {_count_text(self.max_transitions)})"

    @property
    def needs_vae(self) -> bool:
        """Whether the variant embeds images (image states or an embedded reward)."""
        return self.state == "image" or self.reward == "embedded-r"

    @classmethod
    def parse(cls, text: str) -> BatchRLVariant:
        """Parse ``batch-rl:STATE,REWARD[,COUNT]`` (parts in any order; COUNT default 2k).

        Raises:
            SpecError: not a batch-rl name, or an unknown or repeated part.
        """
        head, sep, rest = text.partition(":")
        if head != METHOD_PREFIX:
            raise SpecError(f"{text!r} is not a batch-rl method; write e.g. "
                            f"'{METHOD_PREFIX}:positions,real-r,2k'")
        values: dict[str, Any] = {}
        bad = []
        for part in filter(None, (p.strip() for p in rest.split(","))) if sep else ():
            count = _parse_count(part)
            key = ("state" if part in STATE_KINDS else "reward" if part in REWARD_KINDS
                   else "max_transitions" if count is not None else "")
            if not key or key in values:
                bad.append(part)
                continue
            values[key] = count if key == "max_transitions" else part
        if bad or "state" not in values or "reward" not in values:
            raise SpecError(
                f"{text!r}: a batch-rl method names a state ({'|'.join(STATE_KINDS)}), a reward "
                f"({'|'.join(REWARD_KINDS)}) and optionally a count (2k, 30k, 500, all)"
                + (f"; did not understand {bad}" if bad else ""))
        return cls(**values)


PAPER_VARIANTS: tuple[BatchRLVariant, ...] = tuple(
    BatchRLVariant(s, r, n) for s, r in (("positions", "real-r"), ("image", "real-r"),
                                         ("image", "embedded-r")) for n in (2000, 30000))
"""The six batch-RL rows of Table I."""


# --- the fitting schedule -------------------------------------------------------------------
# --- the data -------------------------------------------------------------------------------
@dataclass
class LabelledData:
    """Labelled transitions (s, a, s') in the variant's state space.

    Attributes:
        domain: the dataset's domain.
        variant: the variant the arrays were made for.
        state / next_state: (N, S) float32 in the state space (positions or embeddings).
        true_next: (N, D) float64 true state of s' (real reward; empty columns when absent).
        embedded_next: (N, L) float32 embedding of o' (embedded reward; None when unused).
        action: (N, A) float32 continuous action parts, env units.
        choice: (N,) int64 discrete part (which block), or None.
        action_names: names of the continuous parts (env action names).
        action_low / action_high: (A,) bounds of the continuous parts.
        env_action_names: the env's full action vector, in order.
        source: the dataset folder, its index hash, and how many transitions were available.
    """

    domain: str
    variant: BatchRLVariant
    state: np.ndarray
    next_state: np.ndarray
    true_next: np.ndarray
    embedded_next: np.ndarray | None
    action: np.ndarray
    choice: np.ndarray | None
    action_names: tuple[str, ...]
    action_low: np.ndarray
    action_high: np.ndarray
    env_action_names: tuple[str, ...]
    source: dict[str, Any]
    vae: VAE | None = None

    def __len__(self) -> int:
        return int(self.state.shape[0])

    @property
    def n_choices(self) -> int:
        """Discrete action choices (0: none)."""
        return 2 if self.choice is not None else 0

    def env_action(self, continuous: np.ndarray, choice: int | None) -> np.ndarray:
        """The env's action vector from the continuous parts and the choice."""
        pos = {n: i for i, n in enumerate(self.action_names)}
        out = np.zeros(len(self.env_action_names), dtype=np.float64)
        for i, name in enumerate(self.env_action_names):
            if name == CHOICE_NAME and choice is not None:
                out[i] = float(choice)
            else:
                out[i] = float(continuous[pos[name]])
        return out


@torch.no_grad()
def embed_images(vae: VAE, images: np.ndarray, batch_size: int = 256) -> np.ndarray:
    """VAE means of (N, H, W, C) uint8 images → (N, L) float32."""
    device = next(vae.parameters()).device
    out = [np.zeros((0, vae.config.latent_dim), np.float32)]
    for i in range(0, len(images), batch_size):
        x = to_tensor(images[i:i + batch_size], device)
        out.append(vae.embed(x).float().cpu().numpy())
    return np.concatenate(out).astype(np.float32)


def load_labelled(dataset: str | Path, variant: BatchRLVariant, *, vae: str | Path | nn.Module |
                  None = None, seed: int = 0, device: str = "cpu") -> LabelledData:
    """The labelled transitions of a dataset, in the variant's state space.

    Every labelled transition of every split (the paper retrains on all the data), in a random
    order fixed by ``seed``, cut to ``variant.max_transitions``.

    Args:
        dataset: the dataset folder (indexed on demand).
        variant: what to build.
        vae: a VAE run directory or model (needed when ``variant.needs_vae``).
        seed: the order the subset is drawn in.
        device: where the VAE runs.

    Raises:
        DatasetError: no index can be built, or no labelled transitions.
        ModelError: a VAE is needed and missing, or the checkpoint is not a VAE.
    """
    from vpa.data.build import build_index
    from vpa.data.index import DatasetIndex
    from vpa.errors import DatasetError
    from vpa.log.remote import dataset_folder
    from vpa.sim import ENV_NAMES, make_env

    folder = dataset_folder(dataset)  # a URI: its local cache
    build_index(folder)
    index = DatasetIndex.open(folder)
    nxt = index.column("next_frame")
    labelled = (index.column("has_action").astype(bool) & (nxt >= 0)
                & (index.column("stream") == STREAM_LABELLED))
    rows = np.flatnonzero(labelled)
    if not len(rows):
        raise DatasetError(f"{dataset}: no labelled transitions (actions with a next frame); "
                           "batch RL needs a labelled (random-poke) recording")
    domain = str(index.column("domain", "episodes")[0])
    available = len(rows)
    rows = rows[np.random.default_rng(seed).permutation(available)]
    rows = np.sort(rows[:variant.max_transitions] if variant.max_transitions else rows)
    # The transition row of each frame-cache row (the row of s' is where its frame is).
    frame = index.column("frame")
    row_of_frame = np.full(int(frame.max()) + 1, -1, dtype=np.int64)
    row_of_frame[frame] = np.arange(len(frame))
    next_rows = row_of_frame[nxt[rows]]

    state_cols = index.state_columns
    true_all = (np.stack([index.column(c) for c in state_cols], axis=1) if state_cols
                else np.zeros((len(frame), 0)))
    true_now, true_next = true_all[rows], true_all[next_rows]
    need_true = variant.state == "positions" or variant.reward == "real-r"
    if need_true and (not state_cols or not np.all(np.isfinite(true_now))
                      or not np.all(np.isfinite(true_next))):
        raise DatasetError(f"{dataset}: {variant.name} needs the true state of every labelled "
                           f"transition (state_* columns); this dataset has "
                           f"{len(state_cols)} state columns with gaps; use an image variant")

    model: VAE | None = None
    emb_now = emb_next = None
    vae_info: dict[str, Any] = {}
    if variant.needs_vae:
        from vpa.act.runs import run_provenance

        model = _vae(vae, device)
        vae_info = ({"model": "vae"} if isinstance(vae, nn.Module) else run_provenance(str(vae)))
        frames = np.asarray(index.frames)
        emb_now = embed_images(model, frames[frame[rows]])
        emb_next = embed_images(model, frames[nxt[rows]])

    env_names: tuple[str, ...] = ()
    low = high = np.zeros(0)
    cont_names: list[str] = []
    cont_cols: list[str] = []
    choice = None
    action_cols = set(index.action_columns)
    if domain in ENV_NAMES:
        with make_env(domain) as env:
            env_names = tuple(env.action_names)
            for name in env_names:
                col = _column(name)
                if col not in action_cols:
                    raise DatasetError(f"{dataset}: action column {col} of {domain} is missing")
                if name == CHOICE_NAME:
                    choice = np.clip(np.rint(index.column(col)[rows]), 0, 1).astype(np.int64)
                else:
                    cont_names.append(name)
                    cont_cols.append(col)
            keep = [i for i, n in enumerate(env_names) if n != CHOICE_NAME]
            low = np.asarray(env.action_low, dtype=np.float64)[keep]
            high = np.asarray(env.action_high, dtype=np.float64)[keep]
    else:
        raise DatasetError(f"{dataset}: domain {domain!r} is not simulated; batch RL acts in "
                           f"a simulated domain ({', '.join(ENV_NAMES)})")
    action = np.stack([index.column(c)[rows] for c in cont_cols], axis=1).astype(np.float32)

    if variant.state == "positions":
        state, next_state = true_now.astype(np.float32), true_next.astype(np.float32)
    else:
        assert emb_now is not None and emb_next is not None
        state, next_state = emb_now, emb_next
    return LabelledData(
        domain=domain, variant=variant, state=state, next_state=next_state,
        true_next=true_next, embedded_next=emb_next if variant.reward == "embedded-r" else None,
        action=action, choice=choice, action_names=tuple(cont_names), action_low=low,
        action_high=high, env_action_names=env_names, vae=model,
        source={"dataset": str(dataset), "index_sha256": index.index_sha256,
                "available_transitions": int(available), "transitions": len(rows),
                "seed": seed, **({"vae": vae_info} if vae_info else {})})


def _column(name: str) -> str:
    from vpa.data.index import column_name

    return column_name("action", name)


def _vae(vae: str | Path | nn.Module | None, device: str) -> VAE:
    from vpa.train.checkpoint import load_model

    if vae is None or vae == "":
        raise ModelError("this batch-rl variant embeds images: give a VAE run (--vae RUN, "
                         "trained with `vpa train vae DATASET`)")
    model = vae if isinstance(vae, nn.Module) else load_model(vae, map_location=device)
    if not isinstance(model, VAE):
        raise ModelError(f"{vae}: is a {type(model).__name__} checkpoint, not a VAE")
    return model.to(device).eval()


# --- rewards --------------------------------------------------------------------------------
def true_distances(domain: str, states: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The domain's distance (:meth:`vpa.sim.Env.distance`) of each row of ``states``.

    Blocks: the L2 norm of the difference; the rope: the mean per-link L2 distance.
    """
    diff = np.asarray(states, np.float64) - np.asarray(goal, np.float64)[None, :]
    p = domains.find(domain)
    if p is not None and p.distance == "mean_link_l2":
        per_link = diff.reshape(diff.shape[0], -1, 2)
        return np.hypot(per_link[..., 0], per_link[..., 1]).mean(axis=1)
    return np.linalg.norm(diff, axis=1)


@dataclass(frozen=True)
class Goal:
    """A goal in every space a variant may need.

    Attributes:
        state: the true goal state (the real reward; the positions variant's Q input).
        embedding: the VAE embedding of the goal image (image states, embedded reward).
    """

    state: np.ndarray
    embedding: np.ndarray | None = None


def rewards(data: LabelledData, goal: Goal) -> np.ndarray:
    """Minus the distance of each s' to the goal in the variant's reward space, (N,)."""
    if data.variant.reward == "real-r":
        return -true_distances(data.domain, data.true_next, goal.state)
    if goal.embedding is None or data.embedded_next is None:
        raise ModelError("embedded-r needs the goal image's embedding and embedded next states")
    diff = data.embedded_next - goal.embedding[None, :].astype(np.float32)
    return -np.linalg.norm(diff.astype(np.float64), axis=1)


def goal_input(data: LabelledData, goal: Goal) -> np.ndarray:
    """The goal in the Q network's state space."""
    if data.variant.state == "positions":
        return np.asarray(goal.state, np.float32)
    if goal.embedding is None:
        raise ModelError("image states need the goal image's embedding")
    return np.asarray(goal.embedding, np.float32)


# --- the fitted Q function ------------------------------------------------------------------
class FittedQ:
    """A Q network fitted to one goal, with the input scalings it was fitted with.

    Attributes:
        net: the network; its states and goals are standardised, its actions in [-1, 1].
        goal: the goal in the state space (unscaled).
        state_mean / state_std: (S,) the standardisation.
        action_low / action_high: (A,) env units of the continuous parts.
        history: per iteration, the mean loss of its last steps and the mean target.
    """

    def __init__(self, net: qnet.QNetwork, goal: np.ndarray, state_mean: np.ndarray,
                 state_std: np.ndarray, action_low: np.ndarray, action_high: np.ndarray,
                 config: FQIConfig) -> None:
        self.net = net
        self.goal = np.asarray(goal, np.float32)
        self.state_mean = np.asarray(state_mean, np.float32)
        self.state_std = np.asarray(state_std, np.float32)
        self.action_low = np.asarray(action_low, np.float64)
        self.action_high = np.asarray(action_high, np.float64)
        self.config = config
        self.history: list[dict[str, float]] = []
        self.seconds = 0.0

    def scale_states(self, states: np.ndarray) -> Tensor:
        """(B, S) → standardised float32 tensor."""
        s = (np.asarray(states, np.float32) - self.state_mean) / self.state_std
        return torch.from_numpy(np.ascontiguousarray(s, dtype=np.float32))

    def scale_actions(self, actions: np.ndarray) -> Tensor:
        """(B, A) env units → [-1, 1]."""
        a = 2.0 * (np.asarray(actions, np.float64) - self.action_low) / (
            self.action_high - self.action_low) - 1.0
        return torch.from_numpy(a.astype(np.float32))

    def unscale_actions(self, actions: Tensor) -> np.ndarray:
        """(B, A) in [-1, 1] → env units."""
        a = actions.detach().cpu().numpy().astype(np.float64)
        return self.action_low + (a + 1.0) * 0.5 * (self.action_high - self.action_low)

    @torch.no_grad()
    def q(self, states: np.ndarray, actions: np.ndarray,
          choices: np.ndarray | None = None) -> np.ndarray:
        """Q values (B,) of env-unit actions in (unscaled) states."""
        s = self.scale_states(states)
        g = self.scale_states(self.goal[None, :]).expand(s.shape[0], -1)
        c = None if choices is None else torch.as_tensor(choices, dtype=torch.int64)
        return self.net(s, g, self.scale_actions(actions), c).numpy()

    @torch.no_grad()
    def act(self, state: np.ndarray, rng: torch.Generator | None = None,
            n_samples: int | None = None) -> tuple[np.ndarray, int | None, float]:
        """The greedy action in ``state``: the best of ``n_samples`` sampled actions.

        Returns:
            (continuous parts in env units (A,), the choice or None, its Q value).
        """
        s = self.scale_states(np.asarray(state, np.float32)[None, :])
        g = self.scale_states(self.goal[None, :])
        best = self.net.max_q(s, g, n_samples or self.config.n_act_samples, rng=rng)
        choice = None if best.choice is None else int(best.choice[0])
        return self.unscale_actions(best.action)[0], choice, float(best.value[0])


def fit_q(data: LabelledData, goal: Goal, config: FQIConfig = DEFAULT_FQI) -> FittedQ:
    """Fit a Q network to one goal by fitted Q-iteration over the labelled transitions.

    Args:
        data: the transitions (:func:`load_labelled`).
        goal: the goal (true state and/or embedding, as the variant needs).
        config: the schedule.

    Returns:
        The fitted Q function (its ``net`` is the :class:`~vpa.models.qnet.QNetwork`).

    Raises:
        ModelError: the goal lacks what the variant needs.
    """
    t0 = time.perf_counter()
    old_threads = torch.get_num_threads()
    if config.threads:
        torch.set_num_threads(config.threads)
    try:
        return _fit(data, goal, config, t0)
    finally:
        if config.threads:
            torch.set_num_threads(old_threads)


def _fit(data: LabelledData, goal: Goal, config: FQIConfig, t0: float) -> FittedQ:
    gen = torch.Generator().manual_seed(config.seed)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    both = np.concatenate([data.state, data.next_state])
    mean = both.mean(axis=0)
    std = np.maximum(both.std(axis=0), 1e-3)
    a_dim = data.action.shape[1]
    net_cfg = make_config(
        "qnet", config.net_preset, state_dim=data.state.shape[1], goal_dim=data.state.shape[1],
        action_dim=a_dim, n_choices=data.n_choices, action_low=(-1.0,) * a_dim,
        action_high=(1.0,) * a_dim, discount=config.discount,
        n_action_samples=config.n_action_samples,
        **({"hidden": tuple(config.hidden)} if config.hidden else {}))
    net = qnet.QNetwork(net_cfg)  # type: ignore[arg-type]
    fq = FittedQ(net, goal_input(data, goal), mean, std, data.action_low, data.action_high,
                 config)
    r = rewards(data, goal)
    scale = float(np.mean(np.abs(r))) or 1.0
    reward = torch.from_numpy((r / scale).astype(np.float32))  # (N,)
    state = fq.scale_states(data.state)  # (N, S)
    next_state = fq.scale_states(data.next_state)  # (N, S)
    action = fq.scale_actions(data.action)  # (N, A)
    choice = None if data.choice is None else torch.from_numpy(data.choice)
    g = fq.scale_states(fq.goal[None, :])  # (1, S)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    n = len(data)
    for it in range(config.iterations):
        # ---- algorithm: Q_{k+1} <- argmin E[(Q(s, g, a) - (r + gamma max_a' Q_k(s', g, a')))^2]
        target_net = copy.deepcopy(net).eval()
        losses = []
        targets = []
        for _ in range(config.steps_per_iteration):
            idx = torch.from_numpy(rng.integers(n, size=min(config.batch_size, n)))
            b = idx.shape[0]
            batch = {STATE: state[idx], GOAL: g.expand(b, -1), ACTION: action[idx],
                     REWARD: reward[idx], NEXT_STATE: next_state[idx]}
            if choice is not None:
                batch[ACTION_CHOICE] = choice[idx]
            if it == 0:
                batch[TARGET] = reward[idx]  # Q_0 = 0: the first iterate fits the reward
            out = qnet.losses(net, batch, target_model=target_net, rng=gen)
            opt.zero_grad(set_to_none=True)
            out["loss"].backward()
            opt.step()
            losses.append(float(out["loss"].detach()))
            targets.append(float(out["target_mean"]))
        # ---- plumbing
        tail = losses[-max(1, len(losses) // 5):]
        fq.history.append({"iteration": it, "loss": float(np.mean(tail)),
                           "target_mean": float(np.mean(targets))})
    net.eval()
    fq.seconds = time.perf_counter() - t0
    return fq


# --- acting ---------------------------------------------------------------------------------
def state_of(data: LabelledData, env: Any, obs: np.ndarray) -> np.ndarray:
    """The variant's state of the current scene: true positions or the embedded image."""
    if data.variant.state == "positions":
        return np.asarray(env.get_state(), np.float32)
    assert data.vae is not None
    return embed_images(data.vae, obs[None])[0]


def goal_of(data: LabelledData, goal_state: np.ndarray, goal_image: np.ndarray) -> Goal:
    """The goal in every space the variant needs (the goal image embedded when it must be)."""
    emb = embed_images(data.vae, goal_image[None])[0] if data.vae is not None else None
    return Goal(np.asarray(goal_state, np.float64), emb)


def run_batch_rl(task: Task, data: LabelledData, out_dir: str | Path, *,
                 config: FQIConfig = DEFAULT_FQI, max_steps: int = 100,
                 episode_id: str | None = None,
                 extra: dict[str, Any] | None = None) -> ExecutionResult:
    """Fit Q to the task's goal, act greedily, and log the run as an execution episode.

    The episode follows the act loop's convention (:class:`vpa.act.execution_log.ExecutionLog`):
    facts.extra ``{"task", "method", "act_config", "models"}`` with ``act_config`` holding the
    variant, the FQI schedule, the data used and the fit's history; a ``distance`` event per
    step; a ``done`` event. Like the act loop, it stops at success or after ``max_steps``.

    Args:
        task: the scene, start and goal.
        data: the labelled transitions (:func:`load_labelled`), in the variant's space.
        out_dir: folder of the execution episode.
        config: the FQI schedule (its seed also seeds the greedy action samples).
        max_steps: the step budget.
        episode_id: the episode id (default ``<task_id>-<method slug>``).
        extra: more facts for the episode.

    Raises:
        SimError: the task's scene or states are invalid.
        ModelError: the task's domain is not the data's.
        LogWriteError: the episode exists already.
    """
    if task.domain != data.domain:
        raise ModelError(f"task {task.task_id!r} is a {task.domain} task; the batch-RL data is "
                         f"from {data.domain}")
    if max_steps < 1:
        raise SpecError(f"max_steps must be >= 1, got {max_steps}")
    t0 = time.perf_counter()
    variant = data.variant
    env = make_task_env(task)
    try:
        goal_state = env.check_state(task.goal_state)
        env.set_state(goal_state)
        goal_image = env.observe()
        env.set_state(task.start_state)
        context = env.context() if env.has_context else None
        fq = fit_q(data, goal_of(data, goal_state, goal_image), config)  # retrained per goal
        act_config = {"method": variant.name, "variant": dataclasses.asdict(variant),
                      "fqi": config.to_dict(), "data": data.source, "max_steps": max_steps,
                      "fit_seconds": round(fq.seconds, 3), "fit_history": fq.history}
        models = {"vae": data.source.get("vae", {})} if data.vae is not None else {}
        eid = episode_id or f"{task.task_id}-{method_slug(variant.name)}"
        gen = torch.Generator().manual_seed(config.seed)
        with ExecutionLog(out_dir, eid, domain=task.domain, env_params=env.params(),
                          action_names=env.action_names, state_names=env.state_names,
                          image_shape=env.image_shape, method=variant.name,
                          extra={"task": task.to_dict(), "act_config": act_config,
                                 "models": models, **(extra or {})},
                          seed=config.seed) as log:
            log.start(goal_image=goal_image, context=context,
                      detail={"task_id": task.task_id, "reset_seed": task.reset_seed})
            obs = env.observe()
            state = env.get_state()
            distance = env.distance(state, goal_state)
            success = bool(env.is_success(state, goal_state))
            log.observe(0, obs, state, distance=distance)
            step = 0
            while not success and step < max_steps:
                cont, choice, _ = fq.act(state_of(data, env, obs), gen)
                obs, _, terminated, _, info = env.step(data.env_action(cont, choice))
                log.action(step, info["action"])
                step += 1
                state, distance, success = info["state"], float(info["distance"]), terminated
                log.observe(step, obs, state, distance=distance)
            reason = "success" if success else "budget"
            path = log.done(step, success=success, final_distance=distance, steps=step,
                            reason=reason)
    finally:
        env.close()
    return ExecutionResult(path=path, success=success, final_distance=distance, steps=step,
                           plans=0, seconds=time.perf_counter() - t0, reason=reason)


def method_slug(name: str) -> str:
    """A method name as a file-name part: ``batch-rl:positions,real-r,2k`` →
    ``batch-rl-positions-real-r-2k``."""
    return re.sub(r"[^0-9A-Za-z]+", "-", name).strip("-")
