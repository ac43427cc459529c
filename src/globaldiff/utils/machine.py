"""The machine a figure was measured on (CPU model, the threads torch uses, its vector unit) and
the code that measured it (the package version and, from a git checkout, its commit).

Wall times on these machines differ by 2-3x between CPUs, so every benchmark, ruler and results
file records this next to its times; a results file also names the commit it was made with, so a
table can say which code trained and scored each row.
"""

from __future__ import annotations

import os
import platform
import subprocess
from functools import lru_cache
from pathlib import Path

__all__ = ["code_version", "cpu_model", "describe_machine", "machine_info"]


def cpu_model() -> str:
    """The CPU's model name as the kernel reports it (``/proc/cpuinfo``), else ``platform``'s."""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text(errors="replace").splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "Model", "Hardware") and value.strip():
                return value.strip()
    return platform.processor() or platform.machine() or "unknown CPU"


def machine_info() -> dict[str, object]:
    """Plain data for a results or benchmark file."""
    import torch

    info: dict[str, object] = {
        "cpu": cpu_model(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "python": platform.python_version(),
    }
    if hasattr(os, "sched_getaffinity"):  # the cores this process may use, e.g. in a container
        info["usable_cpus"] = len(os.sched_getaffinity(0))
    if torch.cuda.is_available():
        info["cuda_device"] = torch.cuda.get_device_name()
    return info


def describe_machine() -> str:
    """One line, e.g. ``AMD EPYC, 2 threads, AVX2, torch 2.13.0+cpu``."""
    info = machine_info()
    line = f"{info['cpu']}, {info['torch_threads']} threads, {info['cpu_capability']}"
    if "cuda_device" in info:
        line += f", {info['cuda_device']}"
    return f"{line}, torch {info['torch']}"


def _git(folder: Path, *args: str) -> str | None:
    try:
        done = subprocess.run(
            ["git", "-C", str(folder), *args], capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):  # no git, or it hung
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@lru_cache(maxsize=1)
def code_version() -> dict[str, object]:
    """``{"globaldiff": version, "git_commit": sha | None, "git_dirty": bool | None}``.

    The commit is that of the git checkout the imported package lives in (an editable install or
    ``PYTHONPATH=<worktree>/src``), and only where the package's own files are tracked there: an
    installed wheel has none, even inside a virtual environment that sits in some repository.
    ``git_dirty``: whether tracked files differ from that commit (untracked files are ignored).
    """
    from importlib import metadata

    package = Path(__file__).resolve().parents[1]
    try:
        version = metadata.version("globaldiff")
    except metadata.PackageNotFoundError:
        version = None
    commit = dirty = None
    if _git(package, "ls-files", "--error-unmatch", "__init__.py") is not None:
        commit = _git(package, "rev-parse", "HEAD")
        status = _git(package, "status", "--porcelain", "--untracked-files=no")
        dirty = None if status is None else bool(status)
    return {"globaldiff": version, "git_commit": commit, "git_dirty": dirty}
