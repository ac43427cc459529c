"""librosa is imported and its numba kernels compiled one process at a time (numba/numba#10128:
processes compiling a cache at once corrupted it, and every later process died with SIGSEGV)."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from filelock import FileLock

from globaldiff.utils import librosa_import
from globaldiff.utils.librosa_import import import_librosa, librosa_lock_path


def test_one_lock_per_numba_cache_location(monkeypatch, tmp_path):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    beside_sources = librosa_lock_path()
    assert beside_sources == librosa_lock_path()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "a"))
    cache_a = librosa_lock_path()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "b"))
    assert len({beside_sources, cache_a, librosa_lock_path()}) == 3


def test_a_process_waits_for_the_lock_before_it_touches_librosa():
    """While the lock is held, a new process does not get librosa; it does, and computes features,
    once the lock is free."""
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
    with FileLock(librosa_lock_path()):
        process = subprocess.Popen(
            [sys.executable, "-c", child], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True,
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
    with FileLock(librosa_lock_path()), pytest.raises(RuntimeError) as error:
        import_librosa.__wrapped__()
    assert str(librosa_lock_path()) in str(error.value)
    assert "stop that process if it hangs" in str(error.value)


def test_the_module_comes_back_with_its_kernels_compiled():
    librosa = import_librosa()
    assert import_librosa() is librosa  # once a process
    assert {"librosa.feature", "librosa.onset", "librosa.core.pitch"} <= set(sys.modules)
