"""Calibration of the metrics' 95% intervals over blocks: how often each method covers the truth.

    python benchmarks/intervals.py [--sets 300] [--blocks 12 24 48] [--json F]

Simulated test sets, each of ``B`` blocks (the resampling units of
``globaldiff.metrics.intervals``), with the structure the real metrics have:

- **ratio metrics** (BeatAlign, diversity, jitter, face errors are all a ratio of block sums):
  each block has a frame count of 250-400 and a skewed per-block mean (gamma(4, 0.25)); the target
  is the ratio estimator's mean over many test sets;
- **FGD**: Gaussian feature rows (``--dim`` features, ``--rows`` rows per block) with a random
  per-block offset (rows of one block are correlated, as consecutive motion is), real and generated
  sets differing in mean and scale; the target is the FGD estimator's mean at this size.

For every method it prints the share of test sets whose interval covers the target (nominal 0.95)
and the mean width relative to the ideal ``2 * 1.96 * sd`` of the estimator over test sets. The
figures in ``docs/metrics.md`` come from this script with its defaults.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from globaldiff.metrics import FrechetGestureDistance, IntervalConfig
from globaldiff.metrics.intervals import block_interval, bootstrap_interval, jackknife_interval


def ratio_coverage(blocks: int, sets: int, rng: np.random.Generator) -> dict[str, tuple]:
    def draw() -> np.ndarray:
        frames = rng.integers(250, 400, blocks).astype(float)
        return np.stack([frames * rng.gamma(4.0, 0.25, blocks), frames], axis=1)

    estimates = np.array([s[:, 0].sum() / s[:, 1].sum() for s in (draw() for _ in range(4000))])
    target, ideal = estimates.mean(), 2 * 1.96 * estimates.std()
    out = {}
    for method in ("jackknife", "bca", "percentile"):
        hits, widths = 0, []
        for _ in range(sets):
            sums = draw()
            lo, hi = block_interval(
                lambda w, s=sums: (w @ s)[:, 0] / (w @ s)[:, 1], blocks,
                IntervalConfig(method=method, resamples=1000),
            )  # fmt: skip
            hits += lo <= target <= hi
            widths.append(hi - lo)
        out[method] = (hits / sets, float(np.mean(widths)) / ideal)
    return out


def fgd_coverage(
    blocks: int, rows: int, dim: int, sets: int, rng: np.random.Generator
) -> dict[str, tuple]:
    def draw() -> FrechetGestureDistance:
        metric = FrechetGestureDistance(dim, block_seconds=10.0)
        for key in range(blocks):  # one 10 s "recording" per block
            starts = np.arange(rows) * 16
            for real, shift, scale in ((True, 0.0, 1.0), (False, 0.1, 1.1)):
                block = rng.normal(0, 0.5, (1, dim))
                x = block + scale * rng.normal(0, 1, (rows, dim)) + shift
                metric.update(torch.from_numpy(x), real, key=key, frames=starts, num_frames=300)
        return metric

    estimates = np.array([float(draw().compute()) for _ in range(150)])
    target, ideal = estimates.mean(), 2 * 1.96 * estimates.std()
    results = {"jackknife": [0, []], "bca": [0, []], "percentile": [0, []], "contains": [0, 0]}
    for _ in range(sets):
        metric = draw()
        point = float(metric.compute())
        statistic, num = metric.block_statistic()
        for method in ("jackknife", "bca", "percentile"):
            if method == "jackknife":
                lo, hi = jackknife_interval(statistic, num)
            else:
                lo, hi = bootstrap_interval(
                    statistic, num, IntervalConfig(method=method, resamples=300)
                )
                results["contains"][0 if method == "bca" else 1] += lo <= point <= hi
            results[method][0] += lo <= target <= hi
            results[method][1].append(hi - lo)
    out = {
        m: (v[0] / sets, float(np.mean(v[1])) / ideal)
        for m, v in results.items()
        if m != "contains"
    }
    out["bootstrap intervals containing the estimate (bca, percentile)"] = tuple(
        c / sets for c in results["contains"]
    )
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sets", type=int, default=300, help="simulated test sets per setting")
    parser.add_argument("--blocks", type=int, nargs="+", default=[12, 24, 48])
    parser.add_argument("--fgd-sets", type=int, default=60)
    parser.add_argument("--dim", type=int, default=16, help="FGD feature width")
    parser.add_argument(
        "--rows", type=int, default=18, help="FGD rows per block (10 s / 16 frames)"
    )
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    figures: dict = {"ratio": {}, "fgd": {}}
    print("coverage of the target (nominal 0.95), width / ideal width")
    for blocks in args.blocks:
        figures["ratio"][blocks] = ratio_coverage(blocks, args.sets, rng)
        cells = ", ".join(
            f"{m} {c:.3f} ({w:.2f}x)" for m, (c, w) in figures["ratio"][blocks].items()
        )
        print(f"  ratio of block sums, {blocks:3d} blocks: {cells}")
    blocks = 24
    figures["fgd"][blocks] = fgd_coverage(blocks, args.rows, args.dim, args.fgd_sets, rng)
    for method, value in figures["fgd"][blocks].items():
        cells = ", ".join(f"{float(v):.3f}" for v in value)
        print(f"  FGD, {blocks} blocks of {args.rows} rows, D={args.dim}: {method}: {cells}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2, default=str))
    return figures


if __name__ == "__main__":
    main()
