"""What a finished episode file must agree with, beyond parsing: the checks every reader runs.

    problems = episode_problems(path, scan, facts)   # [] when the file is consistent

Each problem is one phrase naming the field and the bad value. The facts themselves are
checked when they are parsed (:meth:`~vpa.log.metadata.EpisodeFacts.from_record`); here the
file is checked against them: its name, its status record, its steps and its spec attachment.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

from vpa.constants import (
    ATTACHMENT_SPEC,
    EPISODE_SUFFIX,
    MAX_STEP,
    META_STATUS,
    PARTIAL_SUFFIX,
)
from vpa.errors import LogReadError
from vpa.log.metadata import EpisodeFacts, EpisodeStatus
from vpa.log.scan import Scan


def file_stem(path: Path) -> str | None:
    """The episode id a file name promises: ``x.mcap`` / ``x.mcap.partial`` → ``x``."""
    for suffix in (PARTIAL_SUFFIX, EPISODE_SUFFIX):
        if path.name.endswith(suffix):
            return path.name[: -len(suffix)]
    return None


def episode_problems(path: Path, s: Scan, facts: EpisodeFacts, *,
                     finished: bool = True) -> list[str]:
    """Every way the file disagrees with its facts (empty: consistent).

    Args:
        path: the file (its name must be ``<episode_id>.mcap``, or ``.mcap.partial``).
        s: its scan.
        facts: its parsed ``vpa.episode`` facts.
        finished: the file must end with a valid ``vpa.status`` whose counts match it (False
            for partials and files read as cut short).

    Returns:
        One phrase per problem.
    """
    return record_problems(
        path, facts, top_step=max((m.sequence for m in s.messages), default=-1),
        messages=len(s.messages), status_records=s.metadata_named(META_STATUS),
        attachments=[(a.name, bytes(a.data)) for a in s.attachments], finished=finished)


def record_problems(path: Path, facts: EpisodeFacts, *, top_step: int, messages: int,
                    status_records: Sequence[dict[str, str]],
                    attachments: Sequence[tuple[str, bytes]],
                    finished: bool = True) -> list[str]:
    """:func:`episode_problems` from what any reader collected: the highest step, the
    message count, the ``vpa.status`` records and the (name, bytes) of the attachments."""
    problems = []
    stem = file_stem(path)
    if stem is not None and stem != facts.episode_id:
        problems.append(f"episode_id {facts.episode_id!r} differs from the file name "
                        f"{path.name!r} (a renamed copy? name it {facts.episode_id}"
                        f"{EPISODE_SUFFIX} or remove it)")
    top = top_step
    if top > MAX_STEP:
        problems.append(f"step {top} is beyond the largest step an index stores ({MAX_STEP})")
    if finished:
        if not status_records:
            problems.append(f"no {META_STATUS} record: the recording never finished; if it "
                            "crashed, its .partial is what `vpa recover` takes")
        else:
            try:
                status = EpisodeStatus.from_record(status_records[-1])
            except LogReadError as exc:
                problems.append(str(exc).removeprefix(": "))
            else:
                if status.steps != top + 1:
                    problems.append(f"{META_STATUS} steps = {status.steps}, the file holds "
                                    f"{top + 1} (highest step + 1)")
                if status.messages >= 0 and status.messages != messages:
                    problems.append(f"{META_STATUS} messages = {status.messages}, the file "
                                    f"holds {messages}")
    for name, data in attachments:
        if name == ATTACHMENT_SPEC and facts.spec_sha256:
            digest = hashlib.sha256(data).hexdigest()
            if digest != facts.spec_sha256:
                problems.append(f"attachment {ATTACHMENT_SPEC} has sha256 {digest[:12]}..., "
                                f"spec_sha256 says {facts.spec_sha256[:12]}...; one of them "
                                "was altered")
    return problems
