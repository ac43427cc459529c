"""Output files that are either complete or absent, never half-written."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import socket
import time
import uuid
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    The temporary name keeps ``path``'s suffix, so writers that infer the format from the name
    (matplotlib, numpy) still work, and is unique per call, so concurrent writers (DDP ranks, sweep
    jobs) never share one. The writer creates the file, so it gets the usual umask permissions. On
    error the temporary file is removed and ``path`` keeps whatever it held before.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def file_sha256(path: str | Path) -> str:
    """The sha256 of a file's bytes, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _host() -> str:
    return socket.gethostname().replace(".", "-")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def remove_stale_staging(path: str | Path) -> list[Path]:
    """Remove the staging folders of :func:`atomic_directory` for ``path`` that were left by a
    process of this host that no longer runs (killed mid-build); returns what was removed.

    Folders of live processes, and of other hosts (a shared file system), are left alone.
    """
    path = Path(path)
    removed = []
    if not path.parent.is_dir():
        return removed
    for candidate in path.parent.glob(f".{path.name}.{_host()}.*.partial"):
        try:
            pid = int(candidate.name.rsplit(".", 3)[-3])
        except (ValueError, IndexError):
            continue
        if not _alive(pid):
            shutil.rmtree(candidate, ignore_errors=True)
            removed.append(candidate)
    return removed


@contextlib.contextmanager
def atomic_directory(path: str | Path, replace: bool = False) -> Iterator[Path]:
    """Yield an empty staging folder beside ``path``; publish it as ``path`` if the block succeeds.

    Readers see either the old ``path`` (or none) or the complete new folder, never a partial one.
    An existing empty ``path`` is simply replaced; an existing non-empty one raises
    ``FileExistsError`` (also when another process published first) unless ``replace``, in which
    case the old folder steps aside, the new one takes its place and the old one is deleted (and is
    put back if the swap fails). On error the staging folder is removed; one left by a killed
    process (``kill -9`` skips every cleanup) is removed by the next call for the same ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_staging(path)
    staging = path.with_name(f".{path.name}.{_host()}.{os.getpid()}.{uuid.uuid4().hex[:8]}.partial")
    staging.mkdir()
    try:
        yield staging
        if path.is_dir() and not any(path.iterdir()):
            path.rmdir()
        if not path.exists():
            os.replace(staging, path)
            return
        if not replace:
            raise FileExistsError(f"{path} already exists")
        retired = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.old")
        os.replace(path, retired)
        try:
            os.replace(staging, path)
        except BaseException:
            os.replace(retired, path)
            raise
        shutil.rmtree(retired, ignore_errors=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


@contextlib.contextmanager
def file_lock(path: str | Path, wait: bool = True, timeout: float | None = None) -> Iterator[Path]:
    """Hold an exclusive ``flock`` on ``path`` (created) for the block; yields ``path``.

    ``wait``: block until the lock is free (a cache that one job builds and the others wait for);
    otherwise raise ``BlockingIOError`` at once. ``timeout``: with ``wait``, give up after this
    many seconds with ``TimeoutError``. Either error carries the holder's record (``{"pid",
    "host", "since"}``, which this function writes into the file) as ``error.holder``. The lock
    is the kernel's, so it ends with its process, also on ``kill -9``: a stale file never blocks
    anyone.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    deadline = None if timeout is None else time.monotonic() + timeout
    with open(path, "a+") as handle:
        while True:
            try:
                blocking = wait and deadline is None
                fcntl.flock(handle, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
                break
            except BlockingIOError as busy:
                if wait and time.monotonic() < deadline:
                    time.sleep(0.1)
                    continue
                busy.holder = _holder(handle)
                if not wait:
                    raise
                late = TimeoutError(f"{path} still locked after {timeout} s")
                late.holder = busy.holder
                raise late from busy
        try:
            handle.seek(0)
            handle.truncate()
            since = time.strftime("%Y-%m-%dT%H:%M:%S")
            handle.write(json.dumps({"pid": os.getpid(), "host": _host(), "since": since}))
            handle.flush()
            yield path
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _holder(handle) -> dict:
    """The record a lock's holder wrote into its file (empty while it is being written)."""
    handle.seek(0)
    try:
        return json.loads(handle.read() or "{}")
    except json.JSONDecodeError:
        return {}
