"""Real-time factor and memory of streaming generation over long audio (10 s to 10 min).

    python benchmarks/streaming.py [--model paper|small] [--durations 10 60 600] [--steps 5]
                                   [--precision 32 bf16] [--device cpu|cuda] [--json F]

The generator is built as in ``benchmarks/training.py`` (random weights, no guidance) and streams
random 30 fps audio features window by window (60 frames, 52 new per window) with ``--steps``
steps of the default (official) sampler. Start-up is excluded: one warm-up call on a 2 s clip first (model caches, the
bfloat16 copy of the network, allocator). Per duration: wall seconds, real-time factor RTF =
wall / audio seconds, seconds per audio-minute, and the peak resident-memory growth during the
call (RSS sampled every 50 ms with psutil; without psutil the ``ru_maxrss`` delta, which only
sees growth past the process's earlier peak). Linearity: RTF(longest) / RTF(shortest) should be
about 1, and the memory growth of the longest call minus that of the one before it should be
small (the output is the only thing that grows with the audio).
Goal at paper size: >= 5x faster than real time (RTF <= 0.2) on 2 CPU cores.
"""

from __future__ import annotations

import argparse
import gc
import json
import resource
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import torch

from globaldiff.lightning import GlobalDiffModule

# The sibling scripts are not a package: make them importable however this file was loaded.
if str(Path(__file__).resolve().parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
from training import AUDIO_DIM, SIZES, _module

try:
    import psutil
except ImportError:  # optional: fall back to the coarser ru_maxrss
    psutil = None

FPS = 30
WARMUP_SECONDS = 2.0
RTF_GOAL = 0.2
SAMPLE_PERIOD = 0.05  # seconds between RSS samples


class PeakRSS:
    """Peak resident-memory growth (bytes) over a ``with`` block, sampled in a background thread.

    tracemalloc does not see torch's allocations, so the process RSS is what counts.
    """

    method = "psutil_rss_50ms" if psutil is not None else "ru_maxrss_delta"

    def __enter__(self) -> PeakRSS:
        gc.collect()  # garbage of earlier calls should not be freed (or counted) during this one
        self.growth = 0
        if psutil is None:
            self._start = _ru_maxrss()
            return self
        self._process = psutil.Process()
        self._start = self._peak = self._process.memory_info().rss
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self) -> None:
        while not self._stop.wait(SAMPLE_PERIOD):
            self._peak = max(self._peak, self._process.memory_info().rss)

    def __exit__(self, *exc: object) -> None:
        if psutil is None:
            self.growth = _ru_maxrss() - self._start
            return
        self._stop.set()
        self._thread.join()
        self._peak = max(self._peak, self._process.memory_info().rss)
        self.growth = self._peak - self._start


def _ru_maxrss() -> int:
    """Peak RSS of this process in bytes (Linux reports KiB, macOS bytes)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak if sys.platform == "darwin" else 1024 * peak


def _generator(model: str, device: torch.device) -> GlobalDiffModule:
    """The generator of ``benchmarks/training.py``'s ``generation_rtf`` (L_simple only: the
    losses play no part in sampling), at either size."""
    return _module(model, all_constraints=False).to(device).eval()


def _timed_call(fn: Callable[[], dict], device: torch.device) -> tuple[dict, float, int, float]:
    """Output, wall seconds, peak RSS growth in bytes, CUDA peak growth in MiB (0 on CPU)."""
    if device.type == "cuda":
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats(device)
        cuda_base = torch.cuda.memory_allocated(device)
    with PeakRSS() as memory:
        start = time.perf_counter()
        out = fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
        elapsed = time.perf_counter() - start
    cuda_mb = 0.0
    if device.type == "cuda":
        cuda_mb = (torch.cuda.max_memory_allocated(device) - cuda_base) / 2**20
    return out, elapsed, memory.growth, cuda_mb


def stream(
    module: GlobalDiffModule,
    seconds: float,
    precision: str,
    steps: int,
    device: torch.device,
) -> dict:
    """Figures of one streaming call over ``seconds`` of random audio features."""
    frames = round(seconds * FPS)
    audio = torch.randn(1, frames, AUDIO_DIM, generator=torch.Generator().manual_seed(0))
    audio = audio.to(device)  # made before the memory baseline: the input is not the call's cost
    speaker = torch.tensor([2], device=device)
    out, wall, rss, cuda_mb = _timed_call(
        lambda: module.generate(audio, speaker, precision=precision, steps=steps),
        device,
    )
    assert out["motion"].shape[1] == frames
    figures = {
        "audio_seconds": frames / FPS,
        "wall_seconds": wall,
        "rtf": wall / (frames / FPS),
        "seconds_per_audio_minute": 60 * wall / (frames / FPS),
        "peak_rss_growth_mb": rss / 2**20,
    }
    if device.type == "cuda":
        figures["cuda_peak_growth_mb"] = cuda_mb
    return figures


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model", default="paper", choices=sorted(SIZES))
    parser.add_argument(
        "--durations", type=float, nargs="+", default=[10.0, 60.0, 600.0], help="audio seconds"
    )
    parser.add_argument(
        "--steps", type=int, default=5, help="sampler steps per window (2 network evaluations each)"
    )
    parser.add_argument(
        "--precision", nargs="+", default=["32", "bf16"], choices=["32", "bf16", "auto"]
    )
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)

    device = torch.device(args.device)
    durations = sorted(set(args.durations))
    print(
        f"streaming generation, {args.model} generator, {args.steps} steps of the default sampler "
        f"(filter, 50/50 joins), {device}, "
        f"{torch.get_num_threads()} threads, torch {torch.__version__}, memory: {PeakRSS.method}"
    )
    module = _generator(args.model, device)
    result: dict = {
        "model": args.model,
        "device": str(device),
        "steps": args.steps,
        "solver": module.flow.solver,
        "threads": torch.get_num_threads(),
        "memory_method": PeakRSS.method,
        "precisions": {},
    }
    for precision in args.precision:
        stream(module, WARMUP_SECONDS, precision, args.steps, device)  # start-up, excluded
        per_duration = {}
        for seconds in durations:
            figures = stream(module, seconds, precision, args.steps, device)
            per_duration[f"{seconds:g}s"] = figures
            print(
                f"  {precision:>4} {seconds:6g} s audio: {figures['wall_seconds']:8.2f} s wall, "
                f"RTF {figures['rtf']:.3f} ({figures['seconds_per_audio_minute']:.1f} s per "
                f"audio-minute), peak RSS +{figures['peak_rss_growth_mb']:.1f} MB"
            )
        runs = list(per_duration.values())
        linearity: dict = {"rtf_ratio": None, "memory_diff_mb": None}
        if len(runs) > 1:
            keys = list(per_duration)
            linearity = {
                "rtf_ratio": runs[-1]["rtf"] / runs[0]["rtf"],
                "rtf_ratio_of": f"{keys[-1]}/{keys[0]}",
                "memory_diff_mb": runs[-1]["peak_rss_growth_mb"] - runs[-2]["peak_rss_growth_mb"],
                "memory_diff_of": f"{keys[-1]}-{keys[-2]}",
            }
            print(
                f"  {precision:>4} linearity: RTF {linearity['rtf_ratio_of']} "
                f"{linearity['rtf_ratio']:.2f}x, peak RSS growth {linearity['memory_diff_of']} "
                f"{linearity['memory_diff_mb']:+.1f} MB"
            )
        result["precisions"][precision] = {"durations": per_duration, "linearity": linearity}

    # The goal holds if some precision streams every duration at RTF <= 0.2.
    worst = {
        p: max(r["rtf"] for r in v["durations"].values()) for p, v in result["precisions"].items()
    }
    best_precision = min(worst, key=worst.get)
    met = worst[best_precision] <= RTF_GOAL if args.model == "paper" else None
    result["goal"] = {
        "rtf_max": RTF_GOAL,
        "applies_to": "paper",
        "best_precision": best_precision,
        "worst_rtf": worst[best_precision],
        "met": met,
    }
    verdict = {True: "met", False: "NOT met", None: "not judged (the goal is at paper size)"}[met]
    print(
        f"goal: streaming >= 5x real time at paper size (RTF <= {RTF_GOAL}, every duration): "
        f"{args.model} {best_precision} worst RTF {worst[best_precision]:.3f} "
        f"({1 / worst[best_precision]:.1f}x), {verdict}"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
