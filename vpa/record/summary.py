"""What a recorder run produced (:class:`RecordSummary`), whether it ran in this process, in
worker processes (:mod:`vpa.record.recorder`) or on a backend (:mod:`vpa.record.distributed`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class RecordSummary:
    """What one recorder run produced.

    Attributes:
        spec: spec name.
        folder: the dataset folder.
        domain / stream / seed: what was recorded.
        requested: episodes asked for.
        episodes: episodes finished by this run.
        transitions: transitions in those episodes.
        frames: observation frames in those episodes.
        size_bytes: bytes of those episode files.
        seconds: wall time of the run, start-up included.
        workers: worker count.
        interrupted: the run was stopped before finishing every episode.
        episode_ids: ids of the finished episodes, by index.
        cluster: where the episodes were recorded, when on a :mod:`vpa.parallel` backend.
        present: episodes of the spec and seed the folder held already (finished).
        skipped_partials: ids left alone because a ``.partial`` holds them.
    """

    spec: str
    folder: str
    domain: str
    stream: str
    seed: int
    requested: int
    episodes: int
    transitions: int
    frames: int
    size_bytes: int
    seconds: float
    workers: int
    interrupted: bool = False
    episode_ids: tuple[str, ...] = field(default=(), repr=False)
    cluster: str = ""
    present: int = 0
    skipped_partials: tuple[str, ...] = ()

    @property
    def transitions_per_s(self) -> float:
        """Recording throughput."""
        return self.transitions / self.seconds if self.seconds > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (ids included)."""
        return {"spec": self.spec, "folder": self.folder, "domain": self.domain,
                "stream": self.stream, "seed": self.seed, "requested": self.requested,
                "episodes": self.episodes, "transitions": self.transitions,
                "frames": self.frames, "bytes": self.size_bytes,
                "seconds": round(self.seconds, 3),
                "transitions_per_s": round(self.transitions_per_s, 1),
                "workers": self.workers, "interrupted": self.interrupted,
                "episode_ids": list(self.episode_ids), "cluster": self.cluster,
                "present": self.present, "skipped_partials": list(self.skipped_partials)}

    def lines(self) -> list[str]:
        """Human-readable summary."""
        mib = self.size_bytes / 2**20
        head = "interrupted: " if self.interrupted else ""
        had = f" ({self.present} were there already)" if self.present else ""
        wanted = self.requested - self.present - len(self.skipped_partials)
        if wanted == 0 and not self.episodes:
            return [f"nothing to record: the {self.present} {self.stream} episodes of "
                    f"{self.domain} ({self.spec}, seed {self.seed}) are in {self.folder}"
                    + (f", {len(self.skipped_partials)} more held by a .partial "
                       f"(`vpa recover {self.folder}`)" if self.skipped_partials else "")
                    + "; raise --episodes, or --add, to record more"]
        out = [f"{head}{self.episodes}/{wanted} {self.stream} episodes "
               f"of {self.domain} ({self.spec}, seed {self.seed}) in {self.folder}{had}",
               f"{self.transitions} transitions, {self.frames} frames, {mib:.2f} MiB, "
               f"{self.seconds:.1f} s, {self.transitions_per_s:.0f} transitions/s "
               f"({self.workers} worker{'s' if self.workers > 1 else ''}"
               + (f" on {self.cluster})" if self.cluster else ")")]
        if self.skipped_partials:
            names = ", ".join(self.skipped_partials[:5])
            more = f" and {len(self.skipped_partials) - 5} more" if len(
                self.skipped_partials) > 5 else ""
            out.append(f"skipped {len(self.skipped_partials)} index(es) held by a .partial "
                       f"({names}{more}): another recorder is on them, or one died there; "
                       f"`vpa recover {self.folder}` turns them into episodes")
        return out


# --- the work loop, shared by the in-process path and the worker processes ------------------
