"""The machine a figure was measured on: CPU model, the threads torch uses, its vector unit.

Wall times on these machines differ by 2-3x between CPUs, so every benchmark, ruler and results
file records this next to its times.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

__all__ = ["cpu_model", "describe_machine", "machine_info"]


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
