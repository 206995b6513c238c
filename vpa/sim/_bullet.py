"""Import pybullet without its banner: the C extension prints "pybullet build time" on
import, which every command's output (and ``--json`` consumers reading stderr) would carry."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from types import ModuleType


def _c_fflush() -> None:
    # no libc symbol table (not Linux): the banner shows, nothing worse
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


def _quiet_import() -> ModuleType:
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    try:
        with open(os.devnull, "w") as null:
            for fd in saved:
                os.dup2(null.fileno(), fd)
            import pybullet

            _c_fflush()  # a buffered banner goes to /dev/null too
    finally:
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)
    return pybullet


p = _quiet_import()
