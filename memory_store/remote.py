"""A memory on an object store (s3://, gs://, any fsspec URL zarr accepts): the zarr store of a
URL, and its failures as StoreAccessError.

Endpoint and credentials come from the file system library's own environment, never from the
URL or the config (nothing secret lands in a run's config.yaml): for s3:// that is botocore's
chain, AWS_ENDPOINT_URL (or AWS_ENDPOINT_URL_S3) for an S3-compatible server, AWS_ACCESS_KEY_ID
/ AWS_SECRET_ACCESS_KEY (or AWS_PROFILE, an instance role), AWS_DEFAULT_REGION. Every process
that opens the memory (the launch, each explorer and the learner, on whatever node) needs them.

Why the commit protocol holds there (docs/memory_store.md, "On an object store"): every chunk,
the commit table's included, is one PUT of one whole object, which the store makes visible at
once and whole (old or new object, never a part); a PUT is awaited before the next write of the
protocol starts; and a GET started after a PUT returned reads that PUT (read-after-write
consistency, which S3, GCS and Azure give). No step renames or locks.
"""

from __future__ import annotations

import os

from zarr.storage import FsspecStore

from memory_store.errors import StoreAccessError

# File systems of fsspec that keep directory listings in memory: a writer in another process
# adds explorer groups and objects behind their back, so listings are never cached.
_LISTING_CACHES = {"s3", "s3a", "gs", "gcs", "az", "abfs", "abfss", "adl"}

# How each protocol's missing library is installed.
_PACKAGES = {"s3": "s3fs (pip install -e '.[s3]')", "s3a": "s3fs (pip install -e '.[s3]')", "gs": "gcsfs",
             "gcs": "gcsfs", "az": "adlfs", "abfs": "adlfs", "abfss": "adlfs"}


def protocol(url: str) -> str:
    return url.split("://", 1)[0].lower()


def _options(scheme: str) -> dict:
    """The file system's options for the memory's access pattern."""
    options: dict = {}
    if scheme in _LISTING_CACHES:
        options["use_listings_cache"] = False
    if scheme in ("s3", "s3a"):
        # s3fs asks for an object's size before each whole read, to split big ones into ranged
        # reads; the memory's chunks are small: one GET each halves the requests of a read.
        options["max_concurrency"] = 1
        # fsspec reuses a file system made with the same options: naming the endpoint makes
        # one per endpoint, so a process that points the environment elsewhere is followed.
        endpoint = os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL")
        if endpoint:
            options["endpoint_url"] = endpoint
    return options


def remote_store(url: str, read_only: bool) -> FsspecStore:
    """The zarr store of an object store URL. Raises StoreAccessError for a URL no installed
    library serves or that names no place (s3:// without a bucket)."""
    scheme = protocol(url)
    path = url.split("://", 1)[1]
    if not path.strip("/"):
        raise StoreAccessError(url, "the URL names no bucket or container (expected e.g. s3://bucket/prefix/memory.zarr)")
    options = _options(scheme)
    try:
        return FsspecStore.from_url(url, storage_options=options, read_only=read_only)
    except ImportError as err:
        needed = _PACKAGES.get(scheme, f"the fsspec implementation of {scheme}://")
        raise StoreAccessError(url, f"{scheme}:// needs {needed}: {err}") from err
    except ValueError as err:  # fsspec: "Protocol not known"
        raise StoreAccessError(url, f"no file system serves {scheme}:// ({err})") from err


def access_error(url: str, err: BaseException, doing: str) -> StoreAccessError:
    """What a failed request to the object store says: the endpoint or bucket cannot be used
    (connection refused, no such bucket, access denied), the original error named."""
    reason = f"{doing} failed: {type(err).__name__}: {err}"
    if isinstance(err, FileNotFoundError):
        reason += " (does the bucket exist?)"
    elif isinstance(err, PermissionError) or "Credential" in type(err).__name__:
        reason += " (check the credentials in the environment)"
    else:
        reason += " (is the endpoint reachable? AWS_ENDPOINT_URL for an S3-compatible server)"
    return StoreAccessError(url, reason)


def file_system(url: str):
    """(fsspec file system, path) of an object store URL, with the options the memory's own
    store uses, for the objects beside the memory (its lock). Synchronous."""
    import fsspec

    scheme = protocol(url)
    try:
        return fsspec.core.url_to_fs(url, **_options(scheme))
    except ImportError as err:
        raise StoreAccessError(url, f"{scheme}:// needs {_PACKAGES.get(scheme, scheme)}: {err}") from err
    except ValueError as err:
        raise StoreAccessError(url, f"no file system serves {scheme}:// ({err})") from err
