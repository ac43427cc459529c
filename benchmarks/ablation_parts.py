"""Per-part FGD of a finished ablation sweep: each job's model scored again with the body and hand
evaluators, one folder per job, reported with ``globaldiff-report``.

    python benchmarks/ablation_parts.py outputs/multirun/ablation_synthetic [--checkpoint last] \
        [--out outputs/multirun/ablation_synthetic_parts] [--split test] [--eval-overrides KEY=VALUE ...]
    globaldiff-report outputs/multirun/ablation_synthetic_parts --split test

For every ``results.json`` of the sweep it runs ``globaldiff-eval ckpt_path=<checkpoint>
seed=<the job's seed> metrics.part_evaluators='{body: auto, hands: auto}'``, where the checkpoint
is the one the job evaluated (``--checkpoint evaluated``, the default) or its final state
(``--checkpoint last``: ``checkpoints/last.ckpt``, the model after every training step) (the part
evaluators are trained once into the cache the main one lives in, ``globaldiff.pretrained``) and
writes ``<out>/<job>/results.json`` in the sweep's own format (label, seed, loss, the split's
metrics), so the report gives ``fgd_body`` / ``fgd_hands`` with intervals over seeds next to every
other metric. The evaluation samples as the job's own did (its seed, solver steps and precision),
so on the job's own checkpoint its all-joint FGD must equal the job's: the script checks it and
stops on a mismatch. Jobs already scored are skipped (a rerun continues). ``GLOBALDIFF_ROOT`` must
be the sweep's root.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from globaldiff.report import collect_results
from globaldiff.utils.io import atomic_output

PARTS = "{body: auto, hands: auto}"
# What the report reads from a job besides its split's metrics.
KEPT = (
    "task", "ablation", "ablation_label", "representation", "loss", "seed", "checkpoint",
    "machine", "code",  # the training job's; the scoring's are in its split's metrics
)  # fmt: skip


def score_job(result: dict, checkpoint: str, out: Path, split: str, overrides: list[str]) -> dict:
    """Evaluate one job's ``checkpoint`` with the part evaluators; returns its metrics."""
    run = out / "eval"
    metrics_file = run / "metrics.json"
    if not metrics_file.is_file():
        command = [
            sys.executable, "-m", "globaldiff.cli.eval", f"ckpt_path={checkpoint}",
            f"split={split}", f"seed={int(result['seed'])}", f"metrics.part_evaluators={PARTS}",
            f"hydra.run.dir={run}", "trainer.enable_progress_bar=false", *overrides,
        ]  # fmt: skip
        start = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode:
            sys.exit(f"globaldiff-eval failed for {result['job_dir']}:\n{done.stderr[-3000:]}")
        print(f"  scored in {time.perf_counter() - start:.0f} s", flush=True)
    return json.loads(metrics_file.read_text())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("multirun", type=Path)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--split", default="test", choices=("test", "val"))
    parser.add_argument(
        "--checkpoint", default="evaluated", choices=("evaluated", "last"),
        help="the checkpoint the job evaluated (default) or its final one (checkpoints/last.ckpt)",
    )  # fmt: skip
    parser.add_argument(
        "--eval-overrides", nargs="+", default=[], dest="overrides", metavar="KEY=VALUE",
        help="globaldiff-eval overrides (the sweep's own data / pretrain settings)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    out_root = args.out or args.multirun.with_name(args.multirun.name + "_parts")
    if "GLOBALDIFF_ROOT" not in os.environ:
        print("note: GLOBALDIFF_ROOT is unset; the evaluators are looked up under ./", flush=True)
    results, missing = collect_results(args.multirun)
    if missing:
        print(f"not finished (left out): {', '.join(str(m) for m in missing)}", flush=True)
    for result in results:
        job = Path(result["job_dir"])
        out = out_root / job.relative_to(args.multirun)
        target = out / "results.json"
        if target.is_file():
            continue
        print(f"{job.name}: {result.get('ablation_label')} seed {result.get('seed')}", flush=True)
        checkpoint = str(result["checkpoint"])
        if args.checkpoint == "last":
            checkpoint = str(job / "checkpoints" / "last.ckpt")
        metrics = score_job(result, checkpoint, out, args.split, args.overrides)
        expected = result["splits"][args.split]["fgd"]
        same = Path(checkpoint).resolve() == Path(result["checkpoint"]).resolve()
        if same and not math.isclose(metrics["fgd"], expected, rel_tol=1e-4, abs_tol=1e-6):
            sys.exit(
                f"{job}: FGD {metrics['fgd']} differs from the job's own {expected}: the "
                "evaluation did not sample as the job did (other code, corpus or evaluator?)"
            )
        record = {key: result.get(key) for key in KEPT}
        record.update(source_job=str(job), checkpoint=checkpoint, splits={args.split: metrics})
        with atomic_output(target) as tmp:
            tmp.write_text(json.dumps(record, indent=2, sort_keys=True))
    print(f"globaldiff-report {out_root} --split {args.split}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
