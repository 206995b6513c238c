"""Bag conversion as one task per bag, on a :mod:`vpa.parallel` backend (Ray, a pool).

    with make_backend(ray="local") as backend:
        report = convert_rosbags_on(backend, ["a.bag", "b.bag"], spec, "datasets/rope")

Episode ids come from content (:mod:`vpa.ingest.convert`), so a bag converted on any worker
gives the episodes :func:`~vpa.ingest.rosbag.convert_rosbag` gives in this process; the
report lists them in bag order. A task whose worker died runs again: publishing replaces the
``.partial`` a killed conversion of the same episode left.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from vpa.constants import EPISODE_SUFFIX
from vpa.ingest.convert import ConvertReport, prepare_out
from vpa.ingest.convert_spec import ConvertSpec
from vpa.log.remote import is_uri, open_dataset
from vpa.parallel import Backend


@dataclass(frozen=True)
class BagTask:
    """One bag to convert into a dataset folder."""

    bag: str
    spec: ConvertSpec
    out: str
    threads: int


def convert_task(task: BagTask, attempt: int) -> ConvertReport:
    """Convert one bag (runs on a worker); a rerun of a dead attempt needs nothing cleared.

    Into a URI the bag is converted into the dataset's local cache directory, then each
    episode written is published by one upload that never overwrites
    (:mod:`vpa.log.remote`); one the bucket holds already counts as ``exists``.
    """
    from vpa.ingest.rosbag import convert_rosbag

    if not is_uri(task.out):
        return convert_rosbag([task.bag], task.spec, task.out, workers=task.threads)
    remote = open_dataset(task.out)
    report = convert_rosbag([task.bag], task.spec, remote.cache, workers=task.threads)
    for e in report.episodes:
        local = remote.cache / f"{e.episode_id}{EPISODE_SUFFIX}"
        if remote.exists(local.name):
            e.status = "exists"
            continue
        try:
            remote.publish(local)
            e.status = "written"
        except FileExistsError:  # published meanwhile: the same content (content ids)
            e.status = "exists"
    report.out = task.out
    return report


def convert_rosbags_on(backend: Backend, bags: Sequence[str | Path], spec: ConvertSpec,
                       out: str | Path, *, workers: int = 1,
                       on_bag: Callable[[ConvertReport], None] | None = None) -> ConvertReport:
    """Convert bags into episodes in ``out``, one backend task per bag.

    Args:
        backend: where the tasks run.
        bags: the bags (as :func:`~vpa.ingest.rosbag.convert_rosbag` takes them).
        spec: the conversion spec.
        out: the dataset folder (created if missing; every worker must reach it), or a URI
            (``s3://bucket/prefix``).
        workers: image-decoding threads inside each task.
        on_bag: called with each bag's report as its task completes.

    Returns:
        The reports of every bag, merged in bag order.

    Raises:
        SpecError: the spec maps no image topic.
        ConvertError: bad input in a bag (the first error met).
    """
    from vpa.errors import SpecError

    if not spec.topics.image:
        raise SpecError("no image topic: set [topics] image in the spec or pass --image-topic")
    from vpa.ingest.rosbag import expand_bags

    folder = str(out) if is_uri(out) else str(prepare_out(out))
    # a folder of bags is one task per bag in it, as convert_rosbag takes them one by one
    tasks = [BagTask(str(b), spec, folder, max(0, workers)) for b in expand_bags(bags)]
    reports: dict[int, ConvertReport] = {}
    for i, report in backend.map(convert_task, tasks):
        reports[i] = report
        if on_bag is not None:
            on_bag(report)
    return merge_reports(folder, [reports[i] for i in range(len(tasks))])


_SETTINGS = ("min_frames",)  # the same in every bag's report: not added up


def merge_reports(out: str, reports: Sequence[ConvertReport]) -> ConvertReport:
    """One report of several bags' (in order): lists joined, counts added, flags or-ed."""
    merged = ConvertReport(out=out)
    if not reports:
        return merged
    for f in dataclasses.fields(ConvertReport):
        values = [getattr(r, f.name) for r in reports]
        if f.name == "out":
            continue
        if f.name in _SETTINGS:
            setattr(merged, f.name, values[0])
        elif isinstance(values[0], list):
            setattr(merged, f.name, [v for part in values for v in part])
        elif isinstance(values[0], bool):
            setattr(merged, f.name, any(values))
        else:
            setattr(merged, f.name, sum(values))
    return merged
