"""A real S3 API server on 127.0.0.1 (moto in server mode) for the tests marked ``s3``.

    @pytest.mark.s3
    def test_x(s3_bucket):
        record(spec, s3_bucket.uri("ds"))          # s3://<bucket>/ds
"""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest


@dataclass
class Bucket:
    """A bucket on the local server; ``env`` is what a subprocess needs to reach it."""

    name: str
    env: dict[str, str]
    fs: Any

    def uri(self, prefix: str) -> str:
        """``s3://<bucket>/<prefix>``."""
        return f"s3://{self.name}/{prefix}"

    def keys(self, prefix: str) -> list[str]:
        """Object names under ``prefix`` (fresh listing)."""
        try:
            return sorted(p.rsplit("/", 1)[-1]
                          for p in self.fs.ls(f"{self.name}/{prefix}", refresh=True))
        except FileNotFoundError:
            return []


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def s3_bucket(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Bucket]:
    """A fresh bucket on a moto server started on a free port, stopped after the test;
    ``VPA_CACHE`` in ``tmp_path``."""
    pytest.importorskip("s3fs", reason="the s3 extra: pip install -e '.[s3]'")
    pytest.importorskip("moto.server", reason="the s3 extra: pip install -e '.[s3]'")
    from moto.server import ThreadedMotoServer

    port = _free_port()
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    env = {"AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}", "AWS_ACCESS_KEY_ID": "test",
           "AWS_SECRET_ACCESS_KEY": "test", "AWS_DEFAULT_REGION": "us-east-1",
           "VPA_CACHE": str(tmp_path / "cache")}
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    import s3fs

    s3fs.S3FileSystem.clear_instance_cache()  # no client of an earlier server
    fs = s3fs.S3FileSystem()
    name = f"lab-{port}"  # moto keeps buckets in this process across servers: a new name
    fs.mkdir(name)
    try:
        yield Bucket(name, {**os.environ, **env}, fs)
    finally:
        s3fs.S3FileSystem.clear_instance_cache()
        server.stop()
