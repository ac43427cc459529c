"""How long the synthetic ablation must train: FGD (and the other sequence metrics) of the local
and the full row against training steps, one seed each (issue 17's first measurement).

    # one run per row to the longest length, keeping a checkpoint at every length:
    python benchmarks/ablation_length.py train --root ROOT --work-dir W --steps 1000,2000,4000
    # score every kept checkpoint on the test split, write the table and the plot:
    python benchmarks/ablation_length.py evaluate --root ROOT --work-dir W \
        --out docs/results/ablation_length.csv --plot docs/results/ablation_length.png

The learning rate is constant after its warm-up (the quickstart's schedule), so the checkpoint
of a long run at step N is the model that an N-step run trains; one run per row gives every
length. ``ROOT`` is the ``paths.root_dir`` whose corpus, caches and pretrained VAE / evaluator
are reused (a quickstart's). The rows train side by side, one CPU thread each (``--parallel``);
the wall times are written beside each run (``W/<row>/wall.json``) and are only comparable
between runs made the same way.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from official_recipe import summarize

ROWS = ("local", "global_lj_ls_lm")


def _train_command(args: argparse.Namespace, row: str, run_dir: Path, longest: int) -> list[str]:
    return [
        sys.executable, "-m", "globaldiff.cli.train", "task=generator", f"+ablation={row}",
        f"seed={args.seed}", f"paths.root_dir={args.root}", f"hydra.run.dir={run_dir}",
        f"trainer.max_steps={longest}", "trainer.max_epochs=-1", "trainer.enable_progress_bar=false",
        "print_config=false", "ckpt_path=last",
        "+callbacks.milestones._target_=lightning.pytorch.callbacks.ModelCheckpoint",
        f"+callbacks.milestones.dirpath={run_dir / 'milestones'}",
        f"+callbacks.milestones.every_n_train_steps={min(args.steps)}",
        "+callbacks.milestones.save_top_k=-1", '+callbacks.milestones.filename="step{step:05d}"',
        "+callbacks.milestones.auto_insert_metric_name=false",
        *args.overrides,
    ]  # fmt: skip


def train(args: argparse.Namespace) -> None:
    work = Path(args.work_dir)
    longest = max(args.steps)
    threads = max(1, (os.cpu_count() or 1) // args.parallel)
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    pending = list(args.rows)
    running: list[tuple[str, subprocess.Popen, float]] = []
    while pending or running:
        while pending and len(running) < args.parallel:
            row = pending.pop(0)
            run_dir = work / row
            run_dir.mkdir(parents=True, exist_ok=True)
            log = open(run_dir / "train.out", "a")  # noqa: SIM115 (closed with the process)
            process = subprocess.Popen(
                _train_command(args, row, run_dir, longest), env=env, stdout=log, stderr=log
            )
            running.append((row, process, time.perf_counter()))
            print(f"training {row} to step {longest} in {run_dir}", flush=True)
        time.sleep(5)
        for item in list(running):
            row, process, start = item
            if process.poll() is None:
                continue
            running.remove(item)
            if process.returncode != 0:
                for _, other, _ in running:
                    other.terminate()
                raise SystemExit(f"{row} failed: see {work / row / 'train.out'}")
            wall = {"seconds": time.perf_counter() - start, "parallel": args.parallel,
                    "threads": threads}  # fmt: skip
            (work / row / "wall.json").write_text(json.dumps(wall))
            print(f"{row} done in {wall['seconds'] / 60:.1f} min", flush=True)


def evaluate(args: argparse.Namespace) -> list[dict]:
    work = Path(args.work_dir)
    rows = []
    for row in args.rows:
        wall = (
            json.loads((work / row / "wall.json").read_text())
            if (work / row / "wall.json").is_file()
            else {}
        )
        for steps in sorted(args.steps):
            ckpt = work / row / "milestones" / f"step{steps:05d}.ckpt"
            eval_dir = work / row / f"eval_{args.split}_{steps:05d}"
            if not (eval_dir / "metrics.json").is_file():
                subprocess.run(
                    [sys.executable, "-m", "globaldiff.cli.eval", f"ckpt_path={ckpt}",
                     f"paths.root_dir={args.root}", f"split={args.split}",
                     f"hydra.run.dir={eval_dir}"],
                    check=True, capture_output=True, text=True,
                )  # fmt: skip
            metrics = json.loads((eval_dir / "metrics.json").read_text())
            summary = summarize(row, metrics)
            summary = {"ablation": row, "steps": steps, **summary}
            summary["train_wall_s"] = wall.get("seconds")
            rows.append(summary)
            fgd = summary["fgd"]
            print(
                f"{row:<16} {steps:>5} steps  FGD {fgd:.1f} [{summary['fgd_lo']:.1f}, "
                f"{summary['fgd_hi']:.1f}]  diversity/GT {summary['diversity_ratio']:.2f}  "
                f"jitter/GT {summary['jitter_ratio']:.2f}  BC {summary['beat_align']:.3f} "
                f"(GT {summary['gt_beat_align']:.3f})",
                flush=True,
            )
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        with open(args.out, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    if args.plot:
        _plot(rows, Path(args.plot))
    return rows


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for row in dict.fromkeys(r["ablation"] for r in rows):
        mine = [r for r in rows if r["ablation"] == row]
        steps = [r["steps"] for r in mine]
        fgd = [r["fgd"] for r in mine]
        low = [r["fgd"] - r["fgd_lo"] for r in mine]
        high = [r["fgd_hi"] - r["fgd"] for r in mine]
        axes[0].errorbar(steps, fgd, yerr=[low, high], marker="o", capsize=3, label=row)
        axes[1].plot(steps, [r["diversity_ratio"] for r in mine], marker="o", label=row)
        axes[2].plot(steps, [r["beat_align"] for r in mine], marker="o", label=row)
    gt_bc = rows[0]["gt_beat_align"]
    axes[0].set(xlabel="training steps", ylabel="FGD (test, 95% jackknife)", xscale="log")
    axes[1].axhline(1.0, color="grey", lw=0.8, ls="--")
    axes[1].set(xlabel="training steps", ylabel="Diversity / GT", xscale="log")
    axes[2].axhline(gt_bc, color="grey", lw=0.8, ls="--", label="ground truth")
    axes[2].set(xlabel="training steps", ylabel="BeatAlign", xscale="log")
    for ax in axes:
        ax.legend(fontsize=8)
    fig.suptitle("synthetic ablation: local vs full, one seed, by training length")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    for name in ("train", "evaluate"):
        p = sub.add_parser(name)
        p.add_argument("--root", required=True, help="paths.root_dir with the corpus and caches")
        p.add_argument("--work-dir", required=True)
        p.add_argument("--rows", type=lambda s: s.split(","), default=list(ROWS))
        p.add_argument("--steps", type=lambda s: [int(x) for x in s.split(",")],
                       default=[1000, 2000, 4000])  # fmt: skip
        p.add_argument("--seed", type=int, default=0)
    sub.choices["train"].add_argument("--parallel", type=int, default=2)
    sub.choices["train"].add_argument(
        "overrides", nargs="*", help="more globaldiff-train overrides"
    )
    sub.choices["evaluate"].add_argument("--split", default="test")
    sub.choices["evaluate"].add_argument("--out")
    sub.choices["evaluate"].add_argument("--plot")
    args = parser.parse_args(argv)
    train(args) if args.mode == "train" else evaluate(args)


if __name__ == "__main__":
    main()
