"""librosa is imported and its numba kernels compiled one process at a time (numba/numba#10128:
processes compiling a cache at once corrupted it, and every later process died with SIGSEGV)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from globaldiff.utils import librosa_import
from globaldiff.utils.io import file_lock
from globaldiff.utils.librosa_import import import_librosa, librosa_lock_path


def test_the_lock_lives_in_the_cache_it_guards(monkeypatch, tmp_path):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    beside_sources = librosa_lock_path()
    assert beside_sources.parent.name == "__pycache__"
    assert beside_sources.parent.parent.name == "librosa"
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # differs between pytest workers and SLURM jobs
    assert librosa_lock_path() == beside_sources
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba" / "cache"))
    assert librosa_lock_path() == tmp_path / "numba" / "cache" / "globaldiff-numba.lock"


def test_a_read_only_install_locks_in_the_users_cache_folder(monkeypatch, tmp_path):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(librosa_import.os, "access", lambda path, mode: False)
    lock = librosa_lock_path()
    assert lock.parent == tmp_path / "globaldiff" and lock.name.startswith("librosa-numba-")


def test_a_process_waits_for_the_lock_before_it_touches_librosa(tmp_path):
    """While the lock is held, a new process does not get librosa; it does, and computes features,
    once the lock is free. The process has a temporary folder of its own, as each pytest worker
    has (where a lock in the temporary folder let workers corrupt the cache in CI)."""
    child = (
        "import time\n"
        "from globaldiff.utils.librosa_import import import_librosa\n"
        "print('waiting', flush=True)\n"
        "librosa = import_librosa()\n"
        "print(time.time(), flush=True)\n"
        "from globaldiff.data.audio import LibrosaFeatures\n"
        "import numpy as np\n"
        "y = np.random.default_rng(1).standard_normal(16000).astype(np.float32)\n"
        "print(LibrosaFeatures()(y, 30).shape)\n"
    )
    with file_lock(librosa_lock_path()):
        process = subprocess.Popen(
            [sys.executable, "-c", child], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, env={**os.environ, "TMPDIR": str(tmp_path)},
        )  # fmt: skip
        assert process.stdout.readline().strip() == "waiting", process.communicate()
        time.sleep(10.0)  # a warm import takes a few seconds: unguarded, it would be done
        released = time.time()
    out, err = process.communicate(timeout=300)
    assert process.returncode == 0, err[-2000:]
    got_librosa, shape = out.splitlines()
    assert float(got_librosa) > released
    assert shape == "(30, 67)"


def test_a_lock_held_too_long_is_named_in_the_error(monkeypatch):
    monkeypatch.setattr(librosa_import, "LOCK_TIMEOUT_S", 0.2)
    with file_lock(librosa_lock_path()), pytest.raises(RuntimeError) as error:
        import_librosa.__wrapped__()
    assert str(librosa_lock_path()) in str(error.value)
    assert "stop that process if it hangs" in str(error.value)


def test_the_module_comes_back_with_its_kernels_compiled():
    librosa = import_librosa()
    assert import_librosa() is librosa  # once a process
    assert {"librosa.feature", "librosa.onset", "librosa.core.pitch"} <= set(sys.modules)
