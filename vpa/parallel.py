"""Where independent tasks run: this process, a local process pool, or a Ray cluster.

    backend = make_backend(ray="local")          # or None (local), "auto", "ray://head:10001"
    with backend:
        for i, result in backend.map(record_task, items):
            ...                                  # results in completion order, i = item index

One interface, three engines. ``Serial`` runs each task in this process (no start-up cost);
``Pool`` runs them in ``spawn``-ed processes (:class:`concurrent.futures.ProcessPoolExecutor`);
``Ray`` submits one Ray task per item to a local Ray instance (started here: 127.0.0.1 only,
no dashboard, 2 CPUs) or to an existing cluster. A task is a module-level function
``fn(item, attempt)``: ``attempt`` is 0, and 1, 2, ... when the item is run again after the
process running it died (a killed worker, a lost node), so the task can clear what the dead
attempt left (its ``.partial``). An error raised by a task is not retried: it reaches the
caller as raised (a :class:`~vpa.errors.VpaError` stays one).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from types import TracebackType
from typing import Any, TypeVar

from vpa.errors import ClusterError

T = TypeVar("T")
R = TypeVar("R")
Task = Callable[[Any, int], Any]

RAY_INSTALL = "pip install -e '.[ray]'"
LOCAL = "local"  # `--ray` without an address: start a local Ray instance
LOCAL_RAY_CPUS = 2
DEFAULT_RETRIES = 3  # attempts after a dead worker, per item


class Backend:
    """Runs ``fn(item, attempt)`` over items; a context manager that releases its engine."""

    name = "backend"

    def map(self, fn: Task, items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Run ``fn`` over ``items``; yield ``(index, result)`` as tasks complete.

        Args:
            fn: a module-level function ``fn(item, attempt) -> result`` (picklable).
            items: the task arguments (picklable).

        Yields:
            The item's index and its result, in completion order.

        Raises:
            ClusterError: an item's worker died more often than the backend retries.
            Exception: the first error a task raised, as raised.
        """
        raise NotImplementedError

    def describe(self) -> str:
        """Where the tasks run, in words (for summaries)."""
        return self.name

    def slots(self) -> int:
        """Tasks that run at once."""
        return 1

    def close(self) -> None:
        """Release the engine (stop the pool or disconnect from Ray)."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class Serial(Backend):
    """Every task in this process, in order."""

    name = "this process"

    def map(self, fn: Task, items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        for i, item in enumerate(items):
            yield i, fn(item, 0)


class Pool(Backend):
    """A local pool of ``workers`` spawned processes.

    A dead worker breaks a :class:`ProcessPoolExecutor` as a whole; the pool is then rebuilt
    and the items in flight run again with the next attempt number.
    """

    def __init__(self, workers: int, retries: int = DEFAULT_RETRIES) -> None:
        if workers < 1:
            raise ClusterError(f"workers {workers}: must be >= 1")
        self.workers = workers
        self.retries = retries
        self.name = f"local pool of {workers} process{'es' if workers > 1 else ''}"

    def slots(self) -> int:
        return self.workers

    def map(self, fn: Task, items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        import multiprocessing as mp
        from concurrent.futures.process import BrokenProcessPool

        attempts = [0] * len(items)
        queue = list(range(len(items)))[::-1]
        while queue:
            ex = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"))
            running: dict[Future[Any], int] = {}
            broken: list[int] = []
            try:
                while queue or running:
                    while queue and len(running) < 2 * self.workers:
                        i = queue.pop()
                        running[ex.submit(fn, items[i], attempts[i])] = i
                    done, _ = wait(running, return_when=FIRST_COMPLETED)
                    for fut in done:
                        i = running.pop(fut)
                        try:
                            result = fut.result()
                        except BrokenProcessPool:
                            broken.append(i)
                            continue
                        yield i, result
                    if broken:
                        broken += running.values()
                        break
            finally:
                ex.shutdown(wait=True, cancel_futures=True)
            for i in broken:
                attempts[i] += 1
                if attempts[i] > self.retries:
                    raise ClusterError(f"task {i}: its worker died {attempts[i]} times; "
                                       "giving up (see the worker's log)")
            queue += sorted(broken, reverse=True)


class Ray(Backend):
    """One Ray task per item, on a local Ray instance or an existing cluster.

    Args:
        address: ``None``/``"local"``: start a local instance (127.0.0.1, no dashboard,
            ``num_cpus`` CPUs) and stop it on close; ``"auto"`` or ``"ray://host:port"``
            (or ``host:port``): connect to a running cluster.
        num_cpus: CPUs of a local instance.
        retries: attempts after a dead worker, per item.
        max_in_flight: tasks submitted at once (0: twice the cluster's CPUs).

    Raises:
        ClusterError: Ray is not installed, or the cluster cannot be reached.
    """

    def __init__(self, address: str | None = None, *, num_cpus: int = LOCAL_RAY_CPUS,
                 retries: int = DEFAULT_RETRIES, max_in_flight: int = 0) -> None:
        self.address = None if address in (None, LOCAL) else address
        self.retries = retries
        self.max_in_flight = max_in_flight
        self.ray = _import_ray(local=self.address is None)
        self._owned = False
        if not self.ray.is_initialized():
            kwargs: dict[str, Any] = {"log_to_driver": False, "configure_logging": False,
                                      "runtime_env": _runtime_env(self.address)}
            try:
                if self.address is None:
                    self.ray.init(num_cpus=num_cpus, include_dashboard=False, **kwargs)
                else:
                    self.ray.init(address=self.address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ClusterError(f"ray {self.address or 'local'}: cannot start or reach the "
                                   f"cluster ({type(exc).__name__}: {exc}); start one with "
                                   "`ray start --head` or pass --ray without an address"
                                   ) from exc
            self._owned = True
        ctx = self.ray.get_runtime_context()
        self.gcs_address = str(getattr(ctx, "gcs_address", "") or self.address or "")
        self.name = "ray"

    def slots(self) -> int:
        """CPUs of the cluster now (one task per CPU)."""
        return int(self.ray.cluster_resources().get("CPU", 0))

    def describe(self) -> str:
        nodes = sum(1 for n in self.ray.nodes() if n.get("Alive"))
        kind = "local Ray instance" if self.address is None else "Ray cluster"
        return (f"{kind} {self.gcs_address} ({nodes} node{'s' if nodes != 1 else ''}, "
                f"{self.slots()} CPUs)")

    def map(self, fn: Task, items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        ray = self.ray
        from ray import exceptions as rx

        # Retried here, not by Ray: the task must know it runs again (attempt) to clear what
        # the dead attempt left. Errors of the task itself are never retried.
        remote = ray.remote(fn).options(max_retries=0, retry_exceptions=False, num_cpus=1)
        lost = (rx.WorkerCrashedError, rx.NodeDiedError, rx.ObjectLostError,
                rx.LocalRayletDiedError, rx.TaskCancelledError)
        limit = self.max_in_flight or max(2, 2 * self.slots())
        attempts = [0] * len(items)
        queue = list(range(len(items)))[::-1]
        running: dict[Any, int] = {}
        try:
            while queue or running:
                while queue and len(running) < limit:
                    i = queue.pop()
                    running[remote.remote(items[i], attempts[i])] = i
                ready, _ = ray.wait(list(running), num_returns=1)
                i = running.pop(ready[0])
                try:
                    result = ray.get(ready[0])
                except lost as exc:
                    attempts[i] += 1
                    if attempts[i] > self.retries:
                        raise ClusterError(f"task {i}: its worker died {attempts[i]} times "
                                           f"({type(exc).__name__}); giving up") from exc
                    queue.append(i)
                    continue
                except rx.RayTaskError as exc:
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, BaseException):
                        raise cause from None
                    raise
                yield i, result
        finally:
            for ref in running:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._owned and self.ray.is_initialized():
            self.ray.shutdown()
            self._owned = False


def _import_ray(*, local: bool) -> Any:
    if local:
        # A local instance binds every port to 127.0.0.1: Ray does so when it believes clusters
        # are off, read from this variable at import (and by the processes it starts).
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    try:
        import ray
    except ImportError:
        raise ClusterError(f"--ray needs Ray: {RAY_INSTALL}") from None
    if local and os.environ.get("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER") == "0":
        from ray._private import ray_constants

        ray_constants.ENABLE_RAY_CLUSTER = False  # ray was imported before the variable was set
    return ray


def _runtime_env(address: str | None) -> dict[str, Any]:
    """Workers of a local instance import vpa from where this process does."""
    if address is not None:  # a cluster's nodes have vpa installed (docs/scaling.md)
        return {}
    import vpa

    root = os.path.dirname(os.path.dirname(os.path.abspath(vpa.__file__)))
    path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)
    return {"env_vars": {"PYTHONPATH": path, "OMP_NUM_THREADS":
                         os.environ.get("OMP_NUM_THREADS", "1")}}


def make_backend(ray: str | None = None, workers: int = 1) -> Backend:
    """The backend of a command's ``--ray [ADDRESS]`` and ``--workers N`` flags.

    Args:
        ray: ``None``: no Ray; ``"local"``: a local Ray instance; otherwise a cluster address
            (``auto``, ``ray://host:port``).
        workers: local processes when Ray is not used (1: this process).

    Raises:
        ClusterError: Ray is asked for and missing or unreachable, or ``workers < 1``.
    """
    if ray is not None:
        return Ray(ray)
    if workers < 1:
        raise ClusterError(f"--workers {workers}: must be >= 1")
    return Serial() if workers == 1 else Pool(workers)


def add_ray_argument(parser: Any) -> None:
    """``--ray [ADDRESS]`` on a command's parser (``args.ray``: None, "local" or an address)."""
    parser.add_argument("--ray", nargs="?", const=LOCAL, default=None, metavar="ADDRESS",
                        help="run one task per item on Ray: a local instance (no ADDRESS) or a "
                             f"cluster (auto, ray://HOST:PORT); needs {RAY_INSTALL}")


def progress_bar(total: int, desc: str, unit: str, progress: bool | None) -> Any:
    """The one tqdm bar of a job on stderr (None: only on a terminal)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=False, file=sys.stderr,
                disable=None if progress is None else not progress, dynamic_ncols=True)
