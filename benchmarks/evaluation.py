"""Cost of sequence-level evaluation on the synthetic validation split, next to a training epoch.

    python benchmarks/evaluation.py [--model small] [--steps 5] [--json F]

Times one evaluation of the whole validation split (streaming generation with 5 steps of the default sampler,
FGD features, BeatAlign with librosa onsets, diversity, jitter, face errors, baselines), the 95%
intervals over 10 s blocks on top of it, and one training epoch of the same small generator at the
default batch size, and reports the FGD state's memory.
The evaluation callback runs every 5 epochs by default, so its cost per epoch is a fifth of it.
Weights are random: costs do not depend on training.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import lightning as L
import torch

from globaldiff.data.datamodule import Beat2DataModule
from globaldiff.evaluation import MetricSettings, training_mean_speed
from globaldiff.lightning import GlobalDiffModule
from globaldiff.lightning.evaluation import evaluate_recordings, mean_pose_frame
from globaldiff.lightning.evaluator_module import EvaluatorModule
from globaldiff.losses import ConstraintLosses
from globaldiff.models import FaceTransformer, TwoStreamFlowNet
from globaldiff.models.evaluator import MotionAutoencoder

SIZES = {
    "small": {"width": 128, "depth": 2, "heads": 4},
    "paper": {"width": 384, "depth": 6, "heads": 8},
}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model", default="small", choices=sorted(SIZES))
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument(
        "--minutes", type=float, default=6.0, help="synthetic corpus size (the default data)"
    )
    parser.add_argument(
        "--eval-minutes", type=float, default=4.0, help="val/test size (the default data)"
    )
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        data = Beat2DataModule(
            cache_dir=Path(tmp) / "cache",
            synthetic={"minutes": args.minutes, "eval_minutes": args.eval_minutes},
            progress=False,
        )
        data.prepare_data()
        data.setup()
        torch.manual_seed(0)
        generator = GlobalDiffModule(
            TwoStreamFlowNet(data.audio_dim, **SIZES[args.model]), FaceTransformer(data.audio_dim, width=128, depth=1),
            ConstraintLosses(latent=0),
        )  # fmt: skip
        generator.set_statistics(data.stats)
        evaluator = EvaluatorModule(MotionAutoencoder()).eval()
        recordings = data.recordings("val")
        seconds = sum(len(r["motion"]) for r in recordings) / 30
        settings = MetricSettings()
        speed = training_mean_speed(data.recordings("train"), generator.representation)
        mean_pose = mean_pose_frame(generator.motion_norm.mean)
        evaluation = settings.build(evaluator, speed)
        evaluate_recordings(
            generator, recordings[:1], evaluation, [0], mean_pose, steps=1
        )  # warm-up (librosa JIT)
        evaluation = settings.build(evaluator, speed)
        start = time.perf_counter()
        evaluate_recordings(
            generator, recordings, evaluation, list(range(len(recordings))), mean_pose,
            steps=args.steps,
        )  # fmt: skip
        results = evaluation.compute(intervals=False)
        eval_seconds = time.perf_counter() - start
        start = time.perf_counter()
        evaluation.compute(intervals=True)
        interval_seconds = time.perf_counter() - start
        fgd_bytes = sum(
            t.numel() * t.element_size()
            if hasattr(t, "numel")
            else sum(x.numel() * x.element_size() for x in t)
            for t in evaluation.sources["model"]["fgd"].metric_state.values()
        )

        trainer = L.Trainer(
            max_epochs=2,
            accelerator="cpu",
            logger=False,
            enable_checkpointing=False,
            enable_progress_bar=False,
            enable_model_summary=False,
            limit_val_batches=0,
        )
        timer = {}

        class EpochTimer(L.Callback):
            def on_train_epoch_start(self, trainer, module):
                timer["start"] = time.perf_counter()

            def on_train_epoch_end(self, trainer, module):
                timer["epoch"] = time.perf_counter() - timer["start"]

        trainer.callbacks.append(EpochTimer())
        trainer.fit(generator, datamodule=data)  # the second epoch's time is kept (no start-up)

    figures = {
        "model": args.model,
        "val_sequences": len(recordings),
        "val_seconds": seconds,
        "evaluation_seconds": eval_seconds,
        "interval_seconds": interval_seconds,
        "training_epoch_seconds": timer["epoch"],
        "fgd_state_bytes_per_metric": fgd_bytes,
        "num_frames": results["num_frames"],
    }
    print(
        f"evaluation of the synthetic validation split, {args.model} generator, {args.steps} sampler steps, {torch.get_num_threads()} threads"
    )
    print(
        f"  validation split                 {len(recordings)} sequences, {seconds:.1f} s of audio"
    )
    print(
        f"  one evaluation                   {eval_seconds:8.2f} s (model + 3 baselines, all metrics)"
    )
    print(f"  95% intervals on top             {interval_seconds:8.2f} s (every metric and source)")
    print(f"  one training epoch (batch 32)    {timer['epoch']:8.2f} s")
    print(
        f"  per epoch with every_n_epochs=5  {eval_seconds / 5:8.2f} s ({100 * eval_seconds / 5 / timer['epoch']:.0f}% of an epoch)"
    )
    print(
        f"  FGD state                        {fgd_bytes / 1024:8.1f} KiB per FGD metric (grows with the rows, for the interval)"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return figures


if __name__ == "__main__":
    main()
