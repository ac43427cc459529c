"""The change-by-change table of docs/official-recipe.md: each step towards the official recipe,
measured on the synthetic test split with the evaluation ruler.

    # the sampler steps (rows 1-4), on one trained checkpoint, no retraining:
    python benchmarks/official_recipe.py sampler --checkpoint RUN/checkpoints/best-*.ckpt \
        --evaluator EVAL.ckpt --root ROOT --out docs/figures/recipe_sampler.csv
    # the training steps: one quickstart run directory per row, in order:
    python benchmarks/official_recipe.py runs "label=RUN_DIR" ... --out docs/figures/recipe_training.csv

``ROOT`` is the ``paths.root_dir`` the checkpoint was trained with (its data and caches). The
sampler mode runs ``globaldiff-eval`` once per row with ``sampling.*`` overrides; each row adds one
official sampling behaviour to the previous row. Every row prints jitter / GT, Diversity / GT,
FGD (95% jackknife interval), the mean pose's FGD, BeatAlign and the ground truth's BeatAlign.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

# Cumulative: each row adds its settings to the rows above it (the checkpoint's own sampler first).
SAMPLER_ROWS = (
    ("as trained (ODE midpoint, cross-fade, no filter)", {}),
    ("+1 Savitzky-Golay filter + re-orthonormalisation", {"smoothing_window": 7}),
    ("+2 seed blending at every evaluation", {"seed_blend": 0.5}),
    ("+3 re-interpolating sampler", {"solver": "reinterpolate"}),
    ("+4 50/50 window joins", {"join": "average"}),
)
COLUMNS = (
    "row", "jitter_ratio", "diversity_ratio", "fgd", "fgd_lo", "fgd_hi", "mean_pose_fgd",
    "fgd_vs_mean_pose", "random_clip_fgd", "beat_align", "gt_beat_align", "seconds",
)  # fmt: skip


def summarize(label: str, metrics: dict, seconds: float | None = None) -> dict:
    fgd = metrics.get("fgd")
    lo, hi = metrics.get("fgd_ci") or (None, None)
    mean_pose = metrics.get("mean_pose_fgd")
    return {
        "row": label,
        "jitter_ratio": metrics["jitter"] / metrics["gt_jitter"],
        "diversity_ratio": metrics["diversity"] / metrics["gt_diversity"],
        "fgd": fgd, "fgd_lo": lo, "fgd_hi": hi, "mean_pose_fgd": mean_pose,
        "fgd_vs_mean_pose": None if fgd is None or not mean_pose else fgd / mean_pose,
        "random_clip_fgd": metrics.get("random_clip_fgd"),
        "beat_align": metrics["beat_align"], "gt_beat_align": metrics["gt_beat_align"],
        "seconds": seconds,
    }  # fmt: skip


def sampler_rows(args: argparse.Namespace) -> list[dict]:
    rows, settings = [], {}
    out = Path(args.work_dir)
    for k, (label, change) in enumerate(SAMPLER_ROWS):
        settings = {**settings, **change}
        run_dir = out / f"row{k}"
        command = [
            sys.executable, "-m", "globaldiff.cli.eval", f"ckpt_path={args.checkpoint}",
            f"evaluator_ckpt_path={args.evaluator}", f"paths.root_dir={args.root}",
            f"split={args.split}", f"hydra.run.dir={run_dir}",
            *(f"sampling.{key}={value}" for key, value in settings.items()),
        ]  # fmt: skip
        start = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True, text=True)
        seconds = time.perf_counter() - start
        rows.append(summarize(label, json.loads((run_dir / "metrics.json").read_text()), seconds))
        print(_line(rows[-1]), flush=True)
    return rows


def run_rows(args: argparse.Namespace) -> list[dict]:
    rows = []
    for item in args.runs:
        label, _, run_dir = item.rpartition("=")
        results = json.loads((Path(run_dir) / "results.json").read_text())
        rows.append(summarize(label or run_dir, results["splits"][args.split]))
        print(_line(rows[-1]), flush=True)
    return rows


def _line(row: dict) -> str:
    fgd = (
        "-"
        if row["fgd"] is None
        else f"{row['fgd']:.1f} [{row['fgd_lo']:.1f}, {row['fgd_hi']:.1f}]"
    )
    return (
        f"{row['row']:<52} jitter/GT {row['jitter_ratio']:.2f}  diversity/GT "
        f"{row['diversity_ratio']:.2f}  FGD {fgd} (mean pose {row['mean_pose_fgd']:.1f})  "
        f"BC {row['beat_align']:.3f} (GT {row['gt_beat_align']:.3f})"
    )


def main(argv: list[str] | None = None) -> dict | list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    sampler = sub.add_parser("sampler", help="rows 1-4 on one checkpoint")
    sampler.add_argument("--checkpoint", required=True)
    sampler.add_argument("--evaluator", required=True)
    sampler.add_argument("--root", required=True, help="the paths.root_dir it was trained with")
    sampler.add_argument("--work-dir", default="outputs/official_recipe")
    runs = sub.add_parser("runs", help="training rows: label=run_dir, in order")
    runs.add_argument("runs", nargs="+")
    for p in (sampler, runs):
        p.add_argument("--split", default="test")
        p.add_argument("--out", help="write the rows as CSV")
    args = parser.parse_args(argv)
    rows = sampler_rows(args) if args.mode == "sampler" else run_rows(args)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        with open(args.out, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
    return rows


if __name__ == "__main__":
    main()
