"""Dataset folders on object storage: ``s3://bucket/prefix``, ``gs://...``, ``file://...``.

    ds = open_dataset("s3://lab-data/block-wall")
    ds.publish(Path("/tmp/x/ep.mcap"))     # one complete upload, refused if the name exists
    folder = dataset_folder("s3://lab-data/block-wall")   # a local copy every reader takes

Read and write through fsspec (s3fs: the ``s3`` extra; gcsfs: ``gcs``), never a hand-written
client.
The bucket holds finished episodes only: an episode is recorded locally as a ``.partial``
(in the dataset's cache directory) and published by one PUT under its final name with
``If-None-Match: *`` (s3fs ``mode="create"``), so it appears whole or not at all and is never
overwritten. Readers work on a local cache directory of the dataset,
``$VPA_CACHE/datasets/<sha256 of the URI>`` (default ``~/.cache/vpa``): episodes are
downloaded once (they never change under their name), checked against the listing's sizes,
and the index and frame cache (``vpa build``) live there, rebuilt when the listing changes.
S3 settings (endpoint, credentials) come from botocore's environment (``AWS_ENDPOINT_URL``,
``AWS_ACCESS_KEY_ID``, ...). ``file://`` URIs are plain local folders.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from vpa.constants import EPISODE_SUFFIX, PARTIAL_SUFFIX
from vpa.errors import DatasetError, LogWriteError

S3_INSTALL = "pip install -e '.[s3]' (s3://) or -e '.[gcs]' (gs://)"
_CACHE_ENV = "VPA_CACHE"


def is_uri(path: str | Path) -> bool:
    """Whether ``path`` names object storage (``scheme://...``, ``file://`` excepted)."""
    text = str(path)
    return "://" in text and not text.startswith("file://")


def local_path(path: str | Path) -> Path:
    """A local path, ``file://`` URIs included."""
    text = str(path)
    return Path(text[len("file://"):]) if text.startswith("file://") else Path(text)


def cache_root() -> Path:
    """Where datasets on object storage are cached (``$VPA_CACHE``, default ~/.cache/vpa)."""
    return Path(os.environ.get(_CACHE_ENV) or Path.home() / ".cache" / "vpa")


class RemoteDataset:
    """A dataset folder on object storage.

    Args:
        uri: ``scheme://bucket/prefix``.

    Raises:
        DatasetError: the filesystem layer for the scheme is not installed.
    """

    def __init__(self, uri: str) -> None:
        try:
            from fsspec.core import url_to_fs
        except ImportError:  # pragma: no cover - fsspec comes with the s3 extra
            raise DatasetError(f"{uri}: object storage needs fsspec: {S3_INSTALL}") from None
        self.uri = uri.rstrip("/")
        try:
            self.fs, self.root = url_to_fs(self.uri)
        except (ImportError, ValueError) as exc:
            raise DatasetError(f"{uri}: no filesystem for this URI ({exc}); {S3_INSTALL}"
                               ) from exc

    @property
    def cache(self) -> Path:
        """The local cache directory of this dataset (partials, downloads, the index)."""
        key = hashlib.sha256(self.uri.encode()).hexdigest()[:24]
        return cache_root() / "datasets" / key

    def listing(self) -> dict[str, int]:
        """Episode name → size of every finished episode in the bucket.

        Raises:
            DatasetError: the bucket cannot be listed.
        """
        try:
            entries = self.fs.ls(self.root, detail=True, refresh=True)
        except FileNotFoundError:
            return {}
        except OSError as exc:
            raise DatasetError(f"{self.uri}: cannot list the dataset ({exc})") from exc
        out = {}
        for e in entries:
            name = str(e["name"]).rsplit("/", 1)[-1]
            if e.get("type") == "file" and name.endswith(EPISODE_SUFFIX):
                out[name] = int(e.get("size") or 0)
        return out

    def exists(self, name: str) -> bool:
        """Whether episode file ``name`` is published."""
        return bool(self.fs.exists(f"{self.root}/{name}"))

    def publish(self, local: Path) -> None:
        """Upload a finished episode under its own name, in one request, never overwriting.

        Raises:
            FileExistsError: the name is taken in the bucket.
            LogWriteError: the upload failed (nothing is published).
        """
        if local.name.endswith(PARTIAL_SUFFIX):
            raise LogWriteError(f"{local}: a partial recording is never published")
        target = f"{self.root}/{local.name}"
        try:
            self.fs.put_file(str(local), target, mode="create")
        except FileExistsError:
            raise
        except TypeError:  # a filesystem without exclusive create: check, then put
            if self.fs.exists(target):
                raise FileExistsError(target) from None
            self.fs.put_file(str(local), target)
        except OSError as exc:
            raise LogWriteError(f"{self.uri}/{local.name}: upload failed ({exc}); the episode "
                                f"stays at {local}") from exc

    def pull(self) -> Path:
        """Bring every published episode into the cache directory; that directory.

        A cached episode is kept when its size matches the listing (episodes are never
        rewritten under their name); a download lands under a temporary name first.

        Raises:
            DatasetError: the bucket cannot be read.
        """
        cache = self.cache
        cache.mkdir(parents=True, exist_ok=True)
        for name, size in sorted(self.listing().items()):
            local = cache / name
            if local.is_file() and local.stat().st_size == size:
                continue
            tmp = cache / f".{name}.download"
            try:
                self.fs.get_file(f"{self.root}/{name}", str(tmp))
            except OSError as exc:
                raise DatasetError(f"{self.uri}/{name}: download failed ({exc})") from exc
            os.replace(tmp, local)
        return cache


def open_dataset(uri: str) -> RemoteDataset:
    """The dataset at ``uri`` (see :class:`RemoteDataset`)."""
    return RemoteDataset(uri)


def dataset_folder(path: str | Path) -> Path:
    """The local folder to read a dataset from: the path itself, or the cache of a URI
    (brought up to date with the bucket first).

    Raises:
        DatasetError: the bucket cannot be read, or its filesystem is not installed.
    """
    if not is_uri(path):
        return local_path(path)
    return open_dataset(str(path)).pull()
