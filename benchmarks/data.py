"""Data pipeline throughput: preprocessing, DataLoader, and what a training step consumes.

    python benchmarks/data.py [--minutes 6] [--batch-size 64] [--workers 0 2] [--json F]

1. Preprocessing: a synthetic corpus of ``--minutes`` is preprocessed into a fresh cache
   (motion to 6D, librosa features), reported as recording-minutes per second. librosa's one-off
   JIT warm-up is excluded.
2. DataLoader: training windows per second (60 frames, mirror augmentation on) for each
   ``--workers`` setting.
3. Training-step consumption: windows per second that one real GlobalDiff training step
   consumes (the small generator with every constraint, forward, backward and AdamW, from
   ``benchmarks/training.py``). The goal is a loader at least 10x faster than the step.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from globaldiff.data.audio import LibrosaFeatures
from globaldiff.data.datamodule import Beat2DataModule
from globaldiff.data.synthetic import write_synthetic_beat2


def _loader_rate(data: Beat2DataModule, batches: int) -> float:
    loader = data.train_dataloader()
    iterator = iter(loader)
    next(iterator)  # worker start-up is not throughput
    start, seen = time.perf_counter(), 0
    for _ in range(batches):
        try:
            batch = next(iterator)
        except StopIteration:
            iterator = iter(loader)
            batch = next(iterator)
        seen += len(batch["motion"])
    return seen / (time.perf_counter() - start)


def _step_rate(batch_size: int, steps: int) -> float:
    """Windows per second of the real small-generator training step (all constraints)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "globaldiff_bench_training", Path(__file__).with_name("training.py")
    )
    training = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(training)
    milliseconds = training.training_step_ms("small", True, batch_size, steps)
    return batch_size / (milliseconds / 1000.0)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--minutes", type=float, default=6.0)
    parser.add_argument("--speakers", type=int, default=4)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--batches", type=int, default=50, help="loader batches timed per setting")
    parser.add_argument("--steps", type=int, default=10, help="training steps timed")
    parser.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        start = time.perf_counter()
        root = write_synthetic_beat2(
            tmp / "corpus", args.speakers, args.minutes, seed=0, progress=False
        )
        synth_seconds = time.perf_counter() - start
        encoder = LibrosaFeatures()
        encoder(torch.zeros(16000).numpy(), 30)  # librosa JIT warm-up
        data = Beat2DataModule(
            root=root, cache_dir=tmp / "cache", batch_size=args.batch_size, progress=False
        )
        start = time.perf_counter()
        data.prepare_data()
        prep_seconds = time.perf_counter() - start
        data.setup("fit")
        minutes = (
            sum(r.length for s in data.cache.splits for r in data.cache.split(s).recordings)
            / 30
            / 60
        )
        loader = {}
        for workers in args.workers:
            data.num_workers = workers
            loader[workers] = _loader_rate(data, args.batches)
        step = _step_rate(args.batch_size, args.steps)

    result = {
        "corpus_minutes": minutes,
        "synthetic_corpus_seconds": synth_seconds,
        "preprocess_minutes_per_second": minutes / prep_seconds,
        "loader_windows_per_second": {str(k): v for k, v in loader.items()},
        "train_step_windows_per_second": step,
        "loader_over_step": {str(k): v / step for k, v in loader.items()},
        "threads": torch.get_num_threads(),
    }
    print(
        f"data pipeline, {minutes:.1f} min synthetic corpus ({args.speakers} speakers), "
        f"{torch.get_num_threads()} threads, torch {torch.__version__}"
    )
    print(f"  synthetic corpus written        {synth_seconds:8.2f} s")
    print(
        f"  preprocessing                   {minutes / prep_seconds:8.2f} recording-min/s ({prep_seconds:.2f} s)"
    )
    for workers, rate in loader.items():
        print(
            f"  loader, {workers} workers              {rate:8.0f} windows/s  ({rate / step:.0f}x the step)"
        )
    print(f"  training step (small, all terms) {step:7.0f} windows/s  (batch {args.batch_size})")
    best = max(result["loader_over_step"].values())
    print(
        f"goal: loader >= 10x the training step: {best:.0f}x, {'met' if best >= 10 else 'NOT met'}"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
