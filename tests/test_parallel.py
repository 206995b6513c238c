"""The execution backends: this process, a local pool that outlives dead workers, no Ray."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from support.record_kit import our_stderr, tiny_spec_text

from vpa.errors import ClusterError, SpecError
from vpa.parallel import Pool, Serial, make_backend


def _square(item: int, attempt: int) -> tuple[int, int]:
    return item * item, attempt


def _dies_once(item: tuple[str, int], attempt: int) -> tuple[int, int]:
    marker, value = item
    if value == 2 and attempt == 0:
        Path(marker).write_text("died")
        os._exit(9)  # a worker killed mid-task
    return value * 10, attempt


def _always_dies(item: int, attempt: int) -> int:
    os._exit(9)


def _refuses(item: int, attempt: int) -> int:
    if item == 1:
        raise SpecError(f"item {item}: refused")
    return item


def test_serial_runs_in_order_and_names_itself() -> None:
    with make_backend() as backend:
        assert isinstance(backend, Serial)
        assert list(backend.map(_square, [1, 2, 3])) == [(0, (1, 0)), (1, (4, 0)), (2, (9, 0))]
        assert backend.describe() == "this process" and backend.slots() == 1


def test_pool_reruns_the_items_of_a_dead_worker(tmp_path: Path) -> None:
    marker = tmp_path / "marker"
    with make_backend(workers=2) as backend:
        assert isinstance(backend, Pool) and backend.slots() == 2
        got = dict(backend.map(_dies_once, [(str(marker), v) for v in range(4)]))
    assert marker.read_text() == "died"
    assert {i: r[0] for i, r in got.items()} == {0: 0, 1: 10, 2: 20, 3: 30}
    assert got[2][1] >= 1  # the killed item ran again, told it is a rerun


def test_pool_gives_up_and_passes_task_errors_through() -> None:
    with pytest.raises(ClusterError, match=r"task 0: its worker died 2 times; giving up"):
        list(Pool(1, retries=1).map(_always_dies, [0]))
    with pytest.raises(SpecError, match=r"item 1: refused"):
        list(Pool(2).map(_refuses, [0, 1, 2]))
    with pytest.raises(ClusterError, match=r"--workers 0: must be >= 1"):
        make_backend(workers=0)


def test_ray_flag_without_ray_says_how_to_install_it(tmp_path: Path) -> None:
    spec = tmp_path / "tiny.toml"
    spec.write_text(tiny_spec_text(episodes=1, steps=2))
    code = ("import sys; sys.modules['ray'] = None\n"  # as if Ray were not installed
            "from vpa.cli import main\n"
            f"sys.exit(main(['record', {str(spec)!r}, '--out', {str(tmp_path / 'd')!r}, "
            "'--ray']))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2
    assert our_stderr(run.stderr) == ("vpa record: error: --ray needs Ray: "
                                      "pip install -e '.[ray]'\n")
    assert not (tmp_path / "d").exists()


@pytest.mark.ray
def test_ray_passes_results_and_task_errors_through(ray_backend: object) -> None:
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers lack tests/
    try:
        got = dict(ray_backend.map(_square, list(range(6))))  # type: ignore[attr-defined]
        assert got == {i: (i * i, 0) for i in range(6)}
        with pytest.raises(SpecError, match=r"item 1: refused"):
            list(ray_backend.map(_refuses, [0, 1, 2]))  # type: ignore[attr-defined]
        assert ray_backend.slots() == 2  # type: ignore[attr-defined]
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
