"""Do processes that start together corrupt librosa's numba cache? With and without the lock.

    python benchmarks/librosa_cache_race.py [--trials 8] [--processes 4] [--warm 2]
                                            [--modes plain locked] [--json F]

Each trial gives a fresh, empty ``NUMBA_CACHE_DIR`` to ``--processes`` Python processes started at
once, each with a temporary folder of its own. Each imports librosa and runs the librosa calls of
the project's audio features and onset detection, compiling the numba kernels and writing them to
the cache, as the pytest-xdist workers, multirun jobs or DDP ranks of a fresh install do. Then
``--warm`` more processes start together on the cache that is left, which they only load. A trial
*crashed* if any process died, and *left a corrupt cache* if a process that only loaded it died.

- ``plain``: ``import librosa``, as the project did before ``globaldiff.utils.librosa_import``.
- ``locked``: :func:`globaldiff.utils.librosa_import.import_librosa`, which imports and compiles
  under a file lock.

Prints, for each mode, both counts of trials with 95% Clopper-Pearson intervals, the processes
that crashed (SIGSEGV is -11), the machine and the median wall time of a trial.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from scipy.stats import binomtest

from globaldiff.utils.machine import describe_machine

CHILD = {
    "plain": (
        "import librosa, librosa.feature, librosa.onset\n"
        "from globaldiff.utils.librosa_import import _run_each_kernel\n"
        "_run_each_kernel(librosa)\n"
    ),
    "locked": ("from globaldiff.utils.librosa_import import import_librosa\nimport_librosa()\n"),
}


def _start_together(mode: str, cache_dir: Path, count: int) -> list[int]:
    """Start ``count`` processes of ``mode`` on ``cache_dir`` at once; their exit codes. Each has a
    temporary folder of its own, as pytest workers and scheduler jobs have."""
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    with tempfile.TemporaryDirectory(prefix="tmpdirs-") as tmpdirs:
        children = []
        for k in range(count):
            own_tmp = Path(tmpdirs) / str(k)
            own_tmp.mkdir()
            env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir), "TMPDIR": str(own_tmp)}
            children.append(subprocess.Popen([sys.executable, "-c", CHILD[mode]], env=env, **quiet))
        return [child.wait() for child in children]


def run_mode(mode: str, trials: int, processes: int, warm: int) -> dict:
    codes, seconds = [], []
    for trial in range(trials):
        with tempfile.TemporaryDirectory(prefix="numba-cache-") as folder:
            start = time.perf_counter()
            cold = _start_together(mode, Path(folder), processes)
            loads = _start_together(mode, Path(folder), warm)
            seconds.append(time.perf_counter() - start)
        codes.append({"cold": cold, "warm": loads})
        print(f"  {mode} trial {trial + 1}/{trials}: cold {cold}, warm {loads}", flush=True)
    return summarise(mode, codes, seconds)


def summarise(mode: str, codes: list[dict[str, list[int]]], seconds: list[float]) -> dict:
    """Counts and 95% Clopper-Pearson intervals from each trial's exit codes.

    A trial *crashed* if any of its processes died. It *left a corrupt cache* if a process that
    only loaded the cache died: a compiling process can also die on a pair that is half written
    and then completed by another, and leave a whole cache behind.
    """
    crashed = sum(code != 0 for trial in codes for code in trial["cold"] + trial["warm"])
    with_a_crash = sum(any(c != 0 for c in trial["cold"] + trial["warm"]) for trial in codes)
    corrupt = sum(any(c != 0 for c in trial["warm"]) for trial in codes)

    def interval(k: int) -> list[float]:
        ci = binomtest(k, len(codes)).proportion_ci(0.95, method="exact")
        return [ci.low, ci.high]

    return {
        "mode": mode,
        "trials": len(codes),
        "processes_per_trial": len(codes[0]["cold"]) + len(codes[0]["warm"]),
        "crashed_processes": crashed,
        "trials_with_a_crash": with_a_crash,
        "trials_with_a_crash_ci95": interval(with_a_crash),
        "trials_leaving_a_corrupt_cache": corrupt,
        "trials_leaving_a_corrupt_cache_ci95": interval(corrupt),
        "trial_wall_s_median": sorted(seconds)[len(seconds) // 2],
        "exit_codes": codes,
    }


def print_summary(results: list[dict]) -> None:
    for r in results:
        crash_low, crash_high = r["trials_with_a_crash_ci95"]
        bad_low, bad_high = r["trials_leaving_a_corrupt_cache_ci95"]
        print(
            f"{r['mode']:>7}: a crash in {r['trials_with_a_crash']}/{r['trials']} trials "
            f"(95% CI {crash_low:.2f}-{crash_high:.2f}), a corrupt cache left by "
            f"{r['trials_leaving_a_corrupt_cache']}/{r['trials']} ({bad_low:.2f}-{bad_high:.2f}); "
            f"{r['crashed_processes']}/{r['trials'] * r['processes_per_trial']} processes "
            f"crashed; {r['trial_wall_s_median']:.0f} s a trial"
        )


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=8)
    parser.add_argument("--processes", type=int, default=4, help="started together, cold cache")
    parser.add_argument("--warm", type=int, default=2, help="started together afterwards")
    parser.add_argument("--modes", nargs="+", default=["plain", "locked"], choices=sorted(CHILD))
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)

    print(describe_machine(), flush=True)
    results = [run_mode(m, args.trials, args.processes, args.warm) for m in args.modes]
    print()
    print_summary(results)
    if args.json:
        args.json.write_text(
            json.dumps({"machine": describe_machine(), "results": results}, indent=1)
        )
    return results


if __name__ == "__main__":
    main()
