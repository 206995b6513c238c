"""One local Ray instance (2 CPUs, 127.0.0.1) for every test marked ``ray``.

    @pytest.mark.ray
    def test_x(ray_backend):
        record(spec, folder, backend=ray_backend)
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest


@pytest.fixture(scope="session")
def ray_backend() -> Iterator[Any]:
    """A :class:`vpa.parallel.Ray` backend on a local instance, stopped after the session."""
    pytest.importorskip("ray", reason="the ray extra: pip install -e '.[ray]'")
    from vpa.parallel import Ray

    backend = Ray()
    yield backend
    backend.close()


def kill_worker_writing(path: Path, timeout_s: float = 60.0) -> int:
    """SIGKILL the Ray worker (a child of this process's Ray instance) that has ``path`` open.

    Returns:
        The pid killed.
    """
    import psutil

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for p in psutil.Process().children(recursive=True):
            try:
                if not " ".join(p.cmdline()).startswith("ray::"):
                    continue
                if any(f.path == str(path) for f in p.open_files()):
                    os.kill(p.pid, signal.SIGKILL)
                    return p.pid
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
        time.sleep(0.02)
    raise AssertionError(f"no Ray worker had {path} open within {timeout_s} s")


def wait_for(folder: Path, pattern: str, timeout_s: float = 60.0) -> Path:
    """The first file matching ``pattern`` in ``folder``, waiting for it to appear."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = sorted(folder.glob(pattern)) if folder.is_dir() else []
        if found:
            return found[0]
        time.sleep(0.02)
    raise AssertionError(f"no {pattern} in {folder} within {timeout_s} s")
