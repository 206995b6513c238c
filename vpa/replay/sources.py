"""What to replay: episode files and dataset folders → the episode files, in order.

A file named on the command line is replayed whatever it is called (a ``.partial`` too, with a
warning); an unreadable one is an error. Inside a folder only ``<id>.mcap`` files are
episodes: ``.partial`` files are skipped with a warning (unless picked by id), and an episode
that does not read is skipped with a warning at replay time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from vpa.constants import EPISODE_SUFFIX, PARTIAL_SUFFIX
from vpa.errors import ReplayError
from vpa.log.dataset import list_episodes, list_partials


@dataclass(frozen=True)
class Source:
    """One episode file to replay.

    Attributes:
        path: the file.
        named: given by name (errors reading it stop the replay) rather than found in a folder
            (errors skip it with a warning).
    """

    path: Path
    named: bool

    @property
    def episode_id(self) -> str:
        """The file stem: ``<id>`` of ``<id>.mcap`` or ``<id>.mcap.partial``."""
        return episode_id_of(self.path)

    @property
    def is_partial(self) -> bool:
        """An unfinished recording."""
        return self.path.name.endswith(PARTIAL_SUFFIX)


def episode_id_of(path: Path) -> str:
    """``<id>`` of ``<id>.mcap`` / ``<id>.mcap.partial`` (else the name without its suffix)."""
    name = path.name
    for suffix in (PARTIAL_SUFFIX, EPISODE_SUFFIX):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return path.stem


def _preview(names: Sequence[str], n: int = 5) -> str:
    shown = ", ".join(names[:n])
    return shown + (f" (+{len(names) - n} more)" if len(names) > n else "")


def find_sources(paths: Sequence[str | Path],
                 episode_ids: Sequence[str] = ()) -> tuple[list[Source], list[str]]:
    """The episode files of ``paths``, optionally only those with the given ids.

    Args:
        paths: episode files and dataset folders, in replay order.
        episode_ids: keep only these ids (file stems), in this order; empty keeps all.

    Returns:
        The sources and the warnings about what was left out.

    Raises:
        ReplayError: a path is missing, nothing is left to replay, or an id is not found.
    """
    if not paths:
        raise ReplayError("no PATH given; name episode files (.mcap) or dataset folders")
    wanted = set(episode_ids)
    sources: list[Source] = []
    warnings: list[str] = []
    empties: list[str] = []
    seen: set[Path] = set()
    seen_ids: list[str] = []

    def add(path: Path, named: bool) -> None:
        key = path.resolve()
        if key in seen:
            return
        seen.add(key)
        seen_ids.append(episode_id_of(path))
        if not wanted or episode_id_of(path) in wanted:
            sources.append(Source(path, named))

    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise ReplayError(f"{p}: no such file or directory")
        if not p.is_dir():
            add(p, named=True)
            continue
        episodes = list_episodes(p)
        partials = list_partials(p)
        for q in episodes:
            add(q, named=False)
        seen_ids.extend(episode_id_of(q) for q in partials)
        picked = [q for q in partials if episode_id_of(q) in wanted]
        for q in picked:
            add(q, named=True)
        left = [q.name for q in partials if q not in picked]
        if left:
            warnings.append(f"{p}: skipped {len(left)} unfinished recording(s) "
                            f"{_preview(left)}; replay one by naming it, or run `vpa recover`")
        if not episodes and not partials:
            empties.append(_empty_folder(p))
        elif not episodes:
            empties.append(f"{p}: no finished episodes, only {len(partials)} .partial file(s)")

    if wanted:
        missing = [i for i in episode_ids if i not in seen_ids]
        if missing:
            raise ReplayError(f"--episodes {','.join(missing)}: not found in "
                              f"{', '.join(str(p) for p in paths)}; ids there are "
                              f"{_preview(sorted(set(seen_ids)), 8) or 'none'}")
        order = {i: k for k, i in enumerate(episode_ids)}
        sources.sort(key=lambda s: order[s.episode_id])
    if not sources:
        raise ReplayError("nothing to replay: " + "; ".join(empties or warnings or
                                                            ["no episodes found"]))
    warnings += empties
    return sources, warnings


def _empty_folder(p: Path) -> str:
    """Why a folder holds nothing to replay, pointing into an evaluation run folder."""
    from vpa.evaluate.report import EXECUTIONS_DIR  # only here: evaluate imports a lot

    if list_episodes(p / EXECUTIONS_DIR) if (p / EXECUTIONS_DIR).is_dir() else False:
        return (f"{p}: an evaluation run folder; its episodes are in {p / EXECUTIONS_DIR}: "
                f"replay that (`vpa replay {p / EXECUTIONS_DIR}`)")
    return f"{p}: empty dataset folder (no *{EPISODE_SUFFIX} episodes)"


def check_save_path(save: str | Path | None) -> None:
    """Refuse a ``--save`` path that names a folder or anything but a regular file.

    Raises:
        ReplayError: ``save`` exists and is not a regular file.
    """
    if save is None:
        return
    p = Path(save)
    if p.is_dir():
        raise ReplayError(f"--save {p}: is a folder; give a file name, e.g. {p / 'replay.rrd'}")
    if p.exists() and not p.is_file():
        raise ReplayError(f"--save {p}: exists and is not a regular file; give another name")
