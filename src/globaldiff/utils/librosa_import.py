"""librosa, imported so that many processes starting at once cannot corrupt its numba cache.

librosa compiles its numba kernels with ``cache=True``. A ``guvectorize`` kernel is cached as two
files written one after the other (numba/numba#10128), so processes that compile the same kernel
at the same moment can leave one file of each on disk. That mixed pair loads without an error and
then crashes, with SIGSEGV, every process that calls the kernel, until the files are deleted.
Processes start at once whenever several jobs preprocess a corpus together: pytest-xdist workers,
a Hydra multirun on the joblib launcher, the ranks of a DDP job. Four processes computing the
audio features at once on an empty cache crashed in 12 of 36 trials
(``benchmarks/librosa_cache_race.py``, docs/benchmarks.md).

:func:`import_librosa` therefore imports librosa and runs every kernel the project calls while it
holds a file lock kept in the cache folder itself, so one process at a time writes or reads a
given cache. A cold cache costs the first process about 30 s of compilation while the others
wait. On a warm one the lock and the kernel runs add nothing measurable: a process that imports
librosa this way took 2.2 s, as one that imports the same submodules plainly (AMD EPYC, 2 cores).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import logging
import os
from pathlib import Path
from types import ModuleType

from .io import file_lock

__all__ = ["import_librosa", "librosa_lock_path"]

log = logging.getLogger(__name__)

# A process that holds the lock longer than this is hung, not compiling (a cold compile takes
# about 30 s on 2 cores); the waiter stops with a message naming the lock. The lock is
# utils.io.file_lock, an flock(2): it ends with the process that holds it, so a killed process
# leaves no stale lock behind.
LOCK_TIMEOUT_S = 900.0


def librosa_lock_path() -> Path:
    """The lock file that guards the numba cache of the installed librosa.

    It lives in the cache it guards, so exactly the processes that share a cache share its lock:
    in ``NUMBA_CACHE_DIR`` where that is set, else in ``librosa/__pycache__`` (numba writes each
    kernel's cache beside its source). Where neither can be written, numba keeps its cache in the
    user's cache folder, and so does the lock (``$XDG_CACHE_HOME/globaldiff``, else
    ``~/.cache/globaldiff``). Never in the temporary folder: ``TMPDIR`` differs between the jobs
    of a scheduler and between pytest workers, which share one install.
    """
    spec = importlib.util.find_spec("librosa")
    if spec is None or spec.origin is None:
        raise ImportError(
            "librosa is not installed; it is a dependency of globaldiff: pip install -e ."
        )
    package = Path(spec.origin).parent
    candidates = [Path(os.environ["NUMBA_CACHE_DIR"])] if os.environ.get("NUMBA_CACHE_DIR") else []
    candidates.append(package / "__pycache__")
    for folder in candidates:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(folder, os.W_OK):
            return folder / "globaldiff-numba.lock"
    user_cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "globaldiff"
    user_cache.mkdir(parents=True, exist_ok=True)
    key = hashlib.sha1(str(package).encode()).hexdigest()[:12]
    return user_cache / f"librosa-numba-{key}.lock"


@functools.cache
def import_librosa() -> ModuleType:
    """librosa, with every numba kernel the project calls compiled (or loaded) under the lock.

    The first call of a process waits for the lock, imports librosa's submodules (their
    ``guvectorize`` kernels compile at import), runs the feature and onset functions once on a
    second of noise (the lazily compiled kernels), and releases the lock. Later calls return the
    module at once.
    """
    path = librosa_lock_path()
    with contextlib.ExitStack() as held:
        try:
            held.enter_context(file_lock(path, wait=False))
        except BlockingIOError as busy:
            log.info(
                "waiting for %s: process %s is compiling or loading librosa's numba kernels",
                path, busy.holder.get("pid", "?"),
            )  # fmt: skip
            try:
                held.enter_context(file_lock(path, timeout=LOCK_TIMEOUT_S))
            except TimeoutError as error:
                raise RuntimeError(
                    f"waited {LOCK_TIMEOUT_S:.0f} s for {path}: another process (pid "
                    f"{error.holder.get('pid', '?')}) took it to compile librosa's numba kernels "
                    "and has not let go; stop that process if it hangs (the lock ends with the "
                    "process that holds it)"
                ) from error
        import librosa
        import librosa.feature
        import librosa.onset

        _run_each_kernel(librosa)
    return librosa


def _run_each_kernel(librosa: ModuleType) -> None:
    """Call the librosa functions the project uses, in the dtypes it uses them in."""
    import numpy as np

    sample_rate = 16_000
    y = np.random.default_rng(0).standard_normal(sample_rate).astype(np.float32) * 0.1
    mel = librosa.feature.melspectrogram(y=y, sr=sample_rate, n_fft=1024, hop_length=160)
    librosa.onset.onset_strength(S=librosa.power_to_db(mel), sr=sample_rate)
    librosa.amplitude_to_db(librosa.feature.rms(y=y, frame_length=1024, hop_length=160))
    librosa.yin(y, fmin=65.0, fmax=500.0, sr=sample_rate, frame_length=1024, hop_length=160)
    librosa.onset.onset_detect(y=y, sr=sample_rate, hop_length=512, units="time")
