"""Training-step cost of the constraints, and the real-time factor of streaming generation.

    python benchmarks/training.py [--batch-size 16] [--steps 5] [--seconds 10 60] [--device cpu|cuda]

1. Training step (forward, backward, AdamW) for the small and the paper size, with ``L_simple``
   alone and with every constraint on (positions, anchors, angular matrix, seed, and ``L_m``
   through a frozen VAE of the same size). Goal at paper size: the constraints add <= 25%.
2. Streaming generation at paper size, 5 sampler steps (10 network evaluations per window of
   60 frames, 52 new), no guidance, in float32 and with the bfloat16 copy of the network; real-time
   factor = compute time / audio duration, start-up (model build, first window) excluded.
   Goal: >= 5x faster than real time (RTF <= 0.2) on 2 CPU cores.

Weights are random: costs do not depend on what the model has learnt.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

from globaldiff.kinematics import Skeleton
from globaldiff.lightning import GlobalDiffModule
from globaldiff.lightning.vae_module import MotionVAEModule
from globaldiff.losses import ConstraintLosses
from globaldiff.models import FaceTransformer, TwoStreamFlowNet
from globaldiff.models.vae import MultiScaleMotionVAE
from globaldiff.representation import MotionRepresentation

SIZES = {
    "small": {
        "generator": {"width": 128, "depth": 2, "heads": 4},
        "vae": {"width": 128, "latent_dim": 64, "depth": 1},
    },
    "paper": {
        "generator": {"width": 384, "depth": 6, "heads": 8},
        "vae": {"width": 256, "latent_dim": 128, "depth": 2},
    },
}
AUDIO_DIM = 67
DEVICE = torch.device("cpu")


def _module(size: str, all_constraints: bool) -> GlobalDiffModule:
    torch.manual_seed(0)
    weights = (
        {}
        if all_constraints
        else {"position": 0, "anchor": 0, "angular": 0, "latent": 0, "seed": 0}
    )
    losses = ConstraintLosses(**weights)
    network = TwoStreamFlowNet(AUDIO_DIM, **SIZES[size]["generator"])
    module = GlobalDiffModule(
        network,
        FaceTransformer(AUDIO_DIM),
        losses,
        vae_ckpt_path="in-memory" if all_constraints else None,
    )
    if all_constraints:  # a frozen VAE of the same size stands in for a pretrained checkpoint
        module.attach_vae(MotionVAEModule(MultiScaleMotionVAE(**SIZES[size]["vae"])))
    return module.to(DEVICE)


def _batch(batch_size: int) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    rep = MotionRepresentation("global")
    rot = torch.linalg.qr(torch.randn(batch_size, 60, 55, 3, 3, generator=gen))[0]
    rot = rot * torch.linalg.det(rot)[..., None, None].sign()
    motion = rep.from_local_rotations(
        rot, 0.1 * torch.randn(batch_size, 60, 3, generator=gen)
    ).float()
    batch = {
        "motion": motion,
        "audio": torch.randn(batch_size, 60, AUDIO_DIM, generator=gen),
        "expressions": torch.randn(batch_size, 60, 100, generator=gen),
        "speaker": torch.randint(1, 31, (batch_size,), generator=gen),
        "rest_joints": Skeleton.smplx().rest_joints.expand(batch_size, 55, 3).clone(),
        "index": torch.arange(batch_size),
    }
    return {k: v.to(DEVICE) for k, v in batch.items()}


def training_step_ms(size: str, all_constraints: bool, batch_size: int, steps: int) -> float:
    module = _module(size, all_constraints)
    batch = _batch(batch_size)
    optimizer = torch.optim.AdamW([p for p in module.parameters() if p.requires_grad], lr=1e-4)

    def step():
        optimizer.zero_grad()
        module.compute_losses(batch)["loss"].backward()
        optimizer.step()
        if DEVICE.type == "cuda":
            torch.cuda.synchronize()

    step()  # warm-up
    samples = []
    for _ in range(steps):
        start = time.perf_counter()
        step()
        samples.append(time.perf_counter() - start)
    return 1e3 * statistics.median(samples)


def generation_rtf(seconds: float, precision: str) -> float:
    module = _module("paper", all_constraints=False).eval()
    frames = round(seconds * 30)
    audio = torch.randn(1, frames, AUDIO_DIM, device=DEVICE)
    speaker = torch.tensor([2], device=DEVICE)
    module.generate(audio[:, :60], speaker, precision=precision)  # start-up: first window, caches
    start = time.perf_counter()
    out = module.generate(audio, speaker, precision=precision, steps=5)
    if DEVICE.type == "cuda":
        torch.cuda.synchronize()
    elapsed = time.perf_counter() - start
    assert out["motion"].shape[1] == frames
    return elapsed / seconds


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--steps", type=int, default=5, help="timed training steps per setting")
    parser.add_argument("--sizes", nargs="+", default=["small", "paper"], choices=sorted(SIZES))
    parser.add_argument(
        "--seconds", type=float, nargs="+", default=[10.0, 60.0], help="audio durations to generate"
    )
    parser.add_argument("--precisions", nargs="+", default=["32", "bf16"])
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)

    print(
        f"training step and generation, {torch.get_num_threads()} threads, torch {torch.__version__}"
    )
    result: dict = {"batch_size": args.batch_size, "training_step_ms": {}, "generation_rtf": {}}
    for size in args.sizes:
        simple = training_step_ms(size, False, args.batch_size, args.steps)
        full = training_step_ms(size, True, args.batch_size, args.steps)
        overhead = full / simple - 1
        result["training_step_ms"][size] = {
            "simple": simple,
            "all_constraints": full,
            "overhead": overhead,
        }
        print(
            f"  train step {size:5s} batch {args.batch_size}: L_simple {simple:7.1f} ms, all constraints {full:7.1f} ms (+{100 * overhead:.0f}%)"
        )
    for precision in args.precisions:
        for seconds in args.seconds:
            rtf = generation_rtf(seconds, precision)
            result["generation_rtf"][f"{precision}_{seconds:g}s"] = rtf
            print(
                f"  generate paper, {seconds:5.0f} s audio, {precision:>4}: RTF {rtf:.3f} ({1 / rtf:.1f}x real time)"
            )
    if "paper" in result["training_step_ms"]:
        overhead = result["training_step_ms"]["paper"]["overhead"]
        print(
            f"goal: constraints add <= 25% at paper size: +{100 * overhead:.0f}%, {'met' if overhead <= 0.25 else 'NOT met'}"
        )
    if result["generation_rtf"]:
        best = min(result["generation_rtf"].values())
        print(
            f"goal: generation >= 5x real time at paper size: {1 / best:.1f}x, {'met' if best <= 0.2 else 'NOT met'}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
