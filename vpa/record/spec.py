"""Recorder specs: a TOML file that says what to record, parsed into a frozen dataclass.

    # recorders/block-wall-random-poke.toml
    description = "block-wall, random pokes: labelled transitions"

    [source]
    domain = "block-wall"        # one of vpa.sim.ENV_NAMES
    image_size = 64              # side of the observation images, pixels

    [source.params]              # passed to make_env(domain, **params)
    wall = "random"

    [policy]
    name = "random-poke"         # one of vpa.record.policies.POLICIES

    [record]
    stream = "labelled"          # must be the policy's stream (optional: defaults to it)
    episodes = 100               # episodes 0..99; a rerun records the missing ones (<= 1e6)
    steps_per_episode = 20       # transitions per episode (frames = steps + 1; <= 10000)
    seed = 0                     # episode i is seeded from SeedSequence(seed).spawn()[i]
    flush_every = 8              # steps between flushes (what a crash can lose at most)
    compression = "lz4"

Every problem of a file is reported at once, in one :class:`~vpa.errors.SpecError` naming
the file, the key and the allowed values. Parameters of the domain (``[source.params]``) are
checked by name against the domain's registry entry here, and by value by the domain itself
when the recorder builds it (:func:`check_env`).
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vpa.constants import STREAM_LABELLED, STREAM_OBSERVATION
from vpa.errors import SimError, SpecError
from vpa.log.metadata import sha256_text
from vpa.record.policies import POLICIES, policy_stream

RECORD_STREAMS = (STREAM_LABELLED, STREAM_OBSERVATION)
"""Streams a recorder can produce (executions are written by ``vpa act``)."""

COMPRESSIONS = ("none", "lz4", "zstd")
"""Chunk compressions of the episode files."""

MAX_SEED = 2**63 - 1
MAX_EPISODES = 1_000_000
"""Most episodes one spec and seed name (indices and counters stay small integers)."""
MAX_STEPS_PER_EPISODE = 10_000
"""Most transitions per episode: a reader holds a whole episode file in memory."""


@dataclass(frozen=True)
class RecorderSpec:
    """One recorder spec: a source, a policy, and how much to record.

    Attributes:
        name: the spec's name (file stem, e.g. ``two-block-random-poke``); recorded in every
            episode's facts.
        domain: simulated domain, one of ``vpa.sim.ENV_NAMES`` (``[source] domain``).
        env_params: keyword arguments of ``make_env`` (``[source.params]``); treat as
            read-only.
        image_size: side of the observation images in pixels (``[source] image_size``); must
            match what the domain renders (64 for every domain).
        policy: name of the policy moving the object (``[policy] name``): ``random-poke``
            (robot actions, recorded) or ``human`` (a hand moves it, no action recorded).
        stream: ``labelled`` or ``observation`` (``[record] stream``); fixed by the policy.
        episodes: the episodes ``0 .. episodes-1`` the spec and seed name (``[record]
            episodes``, at most :data:`MAX_EPISODES`); a run records the missing ones.
        steps_per_episode: transitions per episode, at most :data:`MAX_STEPS_PER_EPISODE`;
            an episode has ``steps + 1`` frames.
        seed: the spec seed; episode ``i`` is seeded from ``SeedSequence(seed).spawn()[i]``,
            so the data depends on the seed and the index only, not on the worker count.
        flush_every: steps between flushes to the OS: what a killed recorder loses at most.
        compression: chunk compression of the episode files: ``none``, ``lz4`` or ``zstd``.
        description: free text.
        text: the TOML text itself (attached to every episode; its sha256 is in the facts).
        path: the file it was read from ("" when parsed from text).
        overrides: values given on the command line that differ from the text, by key
            (``episodes``, ``seed``); recorded in the facts beside the spec hash.
    """

    name: str
    domain: str
    policy: str
    stream: str
    episodes: int
    steps_per_episode: int
    seed: int
    env_params: dict[str, Any] = field(default_factory=dict, hash=False)
    image_size: int = 64
    flush_every: int = 8
    compression: str = "lz4"
    description: str = ""
    text: str = field(default="", repr=False)
    path: str = ""
    overrides: dict[str, int] = field(default_factory=dict, hash=False)

    @property
    def sha256(self) -> str:
        """sha256 of the spec text (as stored in the episode facts)."""
        return sha256_text(self.text)

    @property
    def transitions(self) -> int:
        """Transitions one run records: ``episodes * steps_per_episode``."""
        return self.episodes * self.steps_per_episode

    @property
    def where(self) -> str:
        """How error messages name the spec: its path, else its name."""
        return self.path or f"<spec {self.name}>"

    def with_overrides(self, *, episodes: int | None = None, seed: int | None = None
                       ) -> RecorderSpec:
        """A copy with command-line overrides applied (the text stays as written).

        Raises:
            SpecError: an override is out of range.
        """
        problems = []
        changes: dict[str, Any] = {}
        if episodes is not None:
            reason = _episode_count(episodes)
            if reason:
                problems.append(f"--episodes {episodes}: {reason}")
            changes["episodes"] = episodes
        if seed is not None:
            if not 0 <= seed <= MAX_SEED:
                problems.append(f"--seed {seed}: must be in [0, {MAX_SEED}]")
            changes["seed"] = seed
        if problems:
            raise SpecError(f"{self.where}: " + "; ".join(problems))
        changed = {k: v for k, v in changes.items() if getattr(self, k) != v}
        if not changed:
            return self
        return dataclasses.replace(self, **changed, overrides={**self.overrides, **changed})


# --- the schema: table → key → (type, required, check) ---------------------------------------

_REQUIRED = object()
Check = Callable[[Any], str | None]


def _positive(value: Any) -> str | None:
    return None if value >= 1 else "must be >= 1"


def _episode_count(value: Any) -> str | None:
    return None if 1 <= value <= MAX_EPISODES else f"must be in [1, {MAX_EPISODES}]"


def _steps_count(value: Any) -> str | None:
    return (None if 1 <= value <= MAX_STEPS_PER_EPISODE
            else f"must be in [1, {MAX_STEPS_PER_EPISODE}]")


def _seed_range(value: Any) -> str | None:
    return None if 0 <= value <= MAX_SEED else f"must be in [0, {MAX_SEED}]"


def _one_of(allowed: tuple[str, ...], what: str) -> Check:
    def check(value: Any) -> str | None:
        if value in allowed:
            return None
        return f"unknown {what}; allowed: {', '.join(repr(a) for a in allowed)}"
    return check


def _domains() -> tuple[str, ...]:
    from vpa.sim import ENV_NAMES  # imports pybullet: only when a spec is parsed

    return tuple(ENV_NAMES)


def _env_params(domain: str) -> tuple[str, ...] | None:
    """Parameter names ``make_env(domain, ...)`` accepts (None: the sim cannot say)."""
    from vpa.sim import registry

    entry = getattr(registry, "REGISTRY", {}).get(domain)
    names = getattr(entry, "allowed_params", None)
    return tuple(names) if names is not None else None


@dataclass(frozen=True)
class _Key:
    kind: type
    default: Any = _REQUIRED
    check: Check | None = None


def _schema() -> dict[str, dict[str, _Key]]:
    return {
        "": {"description": _Key(str, "")},
        "source": {
            "domain": _Key(str, check=_one_of(_domains(), "domain")),
            "image_size": _Key(int, 64, _positive),
            "params": _Key(dict, {}),
        },
        "policy": {"name": _Key(str, check=_one_of(tuple(POLICIES), "policy"))},
        "record": {
            "stream": _Key(str, None, _one_of(RECORD_STREAMS, "stream")),
            "episodes": _Key(int, check=_episode_count),
            "steps_per_episode": _Key(int, check=_steps_count),
            "seed": _Key(int, check=_seed_range),
            "flush_every": _Key(int, 8, _positive),
            "compression": _Key(str, "lz4", _one_of(COMPRESSIONS, "compression")),
        },
    }


def _type_ok(value: Any, kind: type) -> bool:
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, kind)


_TOML_TYPE = {str: "a string", int: "an integer", dict: "a table"}


def _collect(data: dict[str, Any], problems: list[str]) -> dict[str, Any]:
    """Check ``data`` against the schema; return ``{"table.key": value}`` of valid keys."""
    schema = _schema()
    tables = [t for t in schema if t]
    out: dict[str, Any] = {}
    for key, value in data.items():
        if key in schema[""]:
            continue
        if key not in schema:
            allowed = ", ".join([f"[{t}]" for t in tables] + list(schema[""]))
            problems.append(f"unknown key {key!r}; allowed: {allowed}")
        elif not isinstance(value, dict):
            problems.append(f"{key} must be a table ([{key}]), got {type(value).__name__}")
    for table, keys in schema.items():
        section = data if not table else data.get(table, {})
        if not isinstance(section, dict):
            continue
        prefix = f"{table}." if table else ""
        if table:
            for key in section:
                if key not in keys:
                    problems.append(f"unknown key {prefix}{key}; allowed in [{table}]: "
                                    f"{', '.join(keys)}")
        for key, spec in keys.items():
            full = f"{prefix}{key}"
            if key not in section:
                if spec.default is _REQUIRED:
                    problems.append(f"missing key {full} ({_TOML_TYPE[spec.kind]})")
                else:
                    out[full] = spec.default
                continue
            value = section[key]
            if not _type_ok(value, spec.kind):
                problems.append(f"{full} = {value!r} must be {_TOML_TYPE[spec.kind]}, "
                                f"not {type(value).__name__}")
                continue
            reason = spec.check(value) if spec.check else None
            if reason:
                problems.append(f"{full} = {value!r}: {reason}")
                continue
            out[full] = value
    return out


def parse_spec(text: str, name: str, path: str = "") -> RecorderSpec:
    """Parse and validate a recorder spec's TOML text.

    Args:
        text: the TOML text.
        name: the spec's name (the file stem).
        path: the file it came from, for messages.

    Returns:
        The validated spec.

    Raises:
        SpecError: the text is not TOML or breaks the schema; every problem is listed.
    """
    where = path or f"<spec {name}>"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{where}: not valid TOML: {exc}") from exc
    problems: list[str] = []
    v = _collect(data, problems)
    if "source.domain" in v and "source.params" in v:
        allowed = _env_params(v["source.domain"])
        if allowed is not None:
            problems.extend(
                f"unknown key source.params.{key} for domain {v['source.domain']!r}; "
                f"allowed in [source.params]: {', '.join(allowed)}"
                for key in v["source.params"] if key not in allowed)
    policy = v.get("policy.name")
    stream = v.get("record.stream")
    if policy is not None:
        expected = policy_stream(policy)
        if stream is None:
            stream = expected
        elif stream != expected:
            problems.append(f"record.stream = {stream!r} does not match policy.name = "
                            f"{policy!r}, which records the {expected!r} stream; allowed: "
                            f"{expected!r} (or leave stream out)")
    if problems:
        s = "s" if len(problems) > 1 else ""
        raise SpecError(f"{where}: {len(problems)} problem{s}: " + "; ".join(problems))
    return RecorderSpec(
        name=name, domain=v["source.domain"], env_params=dict(v["source.params"]),
        image_size=v["source.image_size"], policy=v["policy.name"], stream=str(stream),
        episodes=v["record.episodes"], steps_per_episode=v["record.steps_per_episode"],
        seed=v["record.seed"], flush_every=v["record.flush_every"],
        compression=v["record.compression"], description=v["description"], text=text,
        path=path)


def load_spec(path: str | Path) -> RecorderSpec:
    """Read and validate a recorder spec file (its name is the file stem).

    Raises:
        SpecError: the file cannot be read or the spec is invalid.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{p}: cannot read the recorder spec ({exc})") from exc
    return parse_spec(text, name=p.stem, path=str(p))


def check_env(spec: RecorderSpec) -> Any:
    """Build the spec's environment, checking ``[source.params]`` and ``image_size``.

    Returns:
        The environment (the caller closes it).

    Raises:
        SpecError: the domain rejects a parameter, or renders another image size.
    """
    from vpa.sim import make_env

    try:
        env = make_env(spec.domain, **spec.env_params)
    except SimError as exc:
        raise SpecError(f"{spec.where}: source.params: {exc}") from exc
    except TypeError as exc:  # a domain without keyword checking
        raise SpecError(f"{spec.where}: source.params: {exc}") from exc
    h, w, _ = env.image_shape
    if (h, w) != (spec.image_size, spec.image_size):
        env.close()
        raise SpecError(f"{spec.where}: source.image_size = {spec.image_size}: the "
                        f"{spec.domain} domain renders {h}x{w} images; allowed: {h}")
    return env
