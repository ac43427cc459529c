"""Validation curves of an ablation sweep: each row's ``val/loss`` against training steps, one line
per seed, and the step each seed's curve is lowest at (what ``task.evaluate_checkpoint: best``
would score).

    python benchmarks/ablation_curves.py outputs/multirun/ablation_synthetic \
        --out docs/results/ablation_synthetic_curves.csv --plot docs/results/ablation_synthetic_curves.png

Several sweep folders are read together, their rows in the paper's order. Reads every finished
job's ``results.json`` (its row label and seed, ``globaldiff.report``) and ``metrics.csv``
(Lightning's CSV logger, continued across resumes). Each row is plotted against
its own objective, so curves compare a row's seeds and its training length, not rows with each
other (the rows' losses have different terms and, local against global, different targets).
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

from globaldiff.report import _row_order, collect_results, derive_label
from globaldiff.utils.io import atomic_output

KEYS = ("val/loss", "val/loss_simple", "val/loss_face")
ZOOM_FROM = 200  # the plot's y range covers the curves from this step on
PANELS_PER_ROW = 3


def read_curve(metrics_csv: Path) -> dict[str, list[tuple[int, float]]]:
    """``{key: [(step, value), ...]}`` of the validation rows of a job's ``metrics.csv``."""
    curves: dict[str, list[tuple[int, float]]] = defaultdict(list)
    with open(metrics_csv, newline="") as handle:
        for row in csv.DictReader(handle):
            for key in KEYS:
                value = row.get(key)
                if value not in (None, ""):
                    curves[key].append((int(row["step"]), float(value)))
    for points in curves.values():
        points.sort()
    return curves


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "multirun", type=Path, nargs="+", help="sweep folders (or folders of sweeps), read together"
    )
    parser.add_argument(
        "--out", type=Path, required=True, help="CSV: label, seed, step, key, value"
    )
    parser.add_argument("--plot", type=Path, default=None)
    args = parser.parse_args(argv)
    results, missing = [], []
    for folder in args.multirun:
        found, unfinished = collect_results(folder)
        results += found
        missing += unfinished
    if missing:
        print(f"not finished (left out): {', '.join(str(m) for m in missing)}")
    jobs = []
    for result in results:
        path = Path(result["job_dir"]) / "metrics.csv"
        if not path.is_file():
            raise SystemExit(f"{path}: no metrics.csv (the sweep ran without the CSV logger?)")
        jobs.append((derive_label(result), int(result.get("seed", 0)), read_curve(path)))
    jobs.sort(key=lambda job: (_row_order(job[0]), job[1]))
    rows = []
    print(
        f"{'row':<28} {'seed':>4} {'lowest val/loss':>16} {'at step':>8} {'last':>8} {'last step':>9}"
    )
    for label, seed, curves in jobs:
        loss = curves.get("val/loss", [])
        if not loss:
            continue
        best_step, best = min(loss, key=lambda point: point[1])
        last_step, last = loss[-1]
        print(f"{label:<28} {seed:>4} {best:>16.4f} {best_step:>8} {last:>8.4f} {last_step:>9}")
        for key, points in curves.items():
            rows += [(label, seed, step, key, value) for step, value in points]
    with atomic_output(args.out) as tmp, open(tmp, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(("label", "seed", "step", "key", "value"))
        writer.writerows(rows)
    print(f"wrote {args.out}")
    if args.plot:
        plot(jobs, args.plot)
        print(f"wrote {args.plot}")
    return 0


def plot(jobs, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(dict.fromkeys(label for label, _, _ in jobs))
    # At most three panels a row, so that six rows stay readable on a page.
    columns = min(len(labels), PANELS_PER_ROW)
    rows = -(-len(labels) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(5 * columns, 3.6 * rows), squeeze=False)
    for ax in axes.flat[len(labels) :]:
        ax.set_visible(False)
    for ax, label in zip(axes.flat, labels, strict=False):
        for _, seed, curves in (job for job in jobs if job[0] == label):
            steps, values = zip(*curves["val/loss"], strict=True)
            (line,) = ax.plot(steps, values, label=f"seed {seed}", linewidth=1.2)
            best = min(range(len(values)), key=values.__getitem__)
            ax.plot(steps[best], values[best], "o", color=line.get_color())
        # The first few hundred steps fall from ~10: left out of the y range to show the minimum.
        later = [
            value
            for row, _, curves in jobs
            if row == label
            for step, value in curves["val/loss"]
            if step >= ZOOM_FROM
        ]
        if later:
            ax.set_ylim(0.97 * min(later), 1.03 * max(later))
        ax.set_title(f"{label}: val/loss (its own objective)", fontsize=10)
        ax.set_xlabel("training step")
        ax.grid(alpha=0.3)
        ax.legend(title="dot: lowest", fontsize=8)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
