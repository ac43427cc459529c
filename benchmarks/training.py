"""Training-step cost of the constraints, and the real-time factor of streaming generation.

    python benchmarks/training.py [--batch-size 16] [--steps 5] [--seconds 10 60] [--device cpu|cuda]
    python benchmarks/training.py --quickstart-steps 50 [--compare 56bcf7b] [--rounds 2] [--profile]

1. Training step (forward, backward, AdamW) for the small and the paper size, with ``L_simple``
   alone and with every constraint on (positions, anchors, angular matrix, seed, and ``L_m``
   through a frozen VAE of the same size). Goal at paper size: the constraints add <= 25%.
2. Streaming generation at paper size, 5 sampler steps (10 network evaluations per window of
   60 frames, 52 new), no guidance, in float32 and with the bfloat16 copy of the network; real-time
   factor = compute time / audio duration, start-up (model build, first window) excluded.
   Goal: >= 5x faster than real time (RTF <= 0.2) on 2 CPU cores.

3. ``--quickstart-steps N``: the quickstart's generator loop as ``globaldiff-train`` runs it
   (model=small, batch 32, every constraint, the shipped L_m VAE, the face branch, EMA, logging,
   the data loader and the validation cadence of its config), N steps after a warm-up, as
   seconds per step with the share spent in validation; and the loss terms of the initial model
   on the first validation batch (eval mode, seeded: the same on every run). ``--compare REF``
   runs it for the commit REF too (its ``src/`` from ``git archive``, in a subprocess, rounds
   alternating), prints the speed-up and checks that the step-0 losses agree to 1e-5.
   ``--profile`` adds the torch profiler's top entries and a per-component split of one step.

Weights are random: costs do not depend on what the model has learnt.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import lightning as L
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


def _machine() -> str:
    # Imported here: a --compare side runs this file against an older globaldiff without it.
    from globaldiff.utils.machine import describe_machine

    return describe_machine()


# ---------------------------------------------------------------- the quickstart's real loop
QUICKSTART_WARMUP = 10  # steps before timing starts (allocator, first epoch's caches)
# The same for both sides of --compare, so that both learn the same model; the rest is each
# commit's own defaults (its validation cadence included).
QUICKSTART_OVERRIDES = [
    "task.module.motion_normalization=channel",
    "task.evaluate_splits=[]",
    "task.render_clip=false",
    "evaluator_ckpt_path=null",
    "print_config=false",
    "trainer.max_epochs=-1",
]


class StepTimer(L.Callback):
    """Seconds per training step after ``warmup`` steps (validation included), the time spent
    validating, and the loss terms of the initial model on the first validation batch."""

    def __init__(self, warmup: int, output: str, profile_steps: int = 0) -> None:
        self.warmup, self.output, self.profile_steps = warmup, Path(output), profile_steps
        self.start: float | None = None
        self.validating = 0.0
        self.result: dict = {}
        self.profiler = None

    def on_train_start(self, trainer, module) -> None:
        batch = next(iter(trainer.datamodule.val_dataloader()))
        batch = {k: v.to(module.device) if torch.is_tensor(v) else v for k, v in batch.items()}
        module.eval()
        with torch.no_grad():
            terms = module.compute_losses(batch, train=False)
        module.train()
        self.result["step0_losses"] = {k: float(v) for k, v in terms.items()}

    def on_train_batch_start(self, trainer, module, batch, batch_idx) -> None:
        if self.start is None and trainer.global_step == self.warmup:
            self.start = time.perf_counter()
            if self.profile_steps:
                from torch.profiler import ProfilerActivity, profile

                self.profiler = profile(activities=[ProfilerActivity.CPU])
                self.profiler.__enter__()
        if self.profiler is not None and trainer.global_step == self.warmup + self.profile_steps:
            self.profiler.__exit__(None, None, None)
            averages = self.profiler.key_averages()
            self.profiler = None
            top = sorted(averages, key=lambda e: e.self_cpu_time_total, reverse=True)[:15]
            total = sum(e.self_cpu_time_total for e in averages)
            self.result["profile"] = [
                {"op": e.key, "self_ms_per_step": e.self_cpu_time_total / 1e3 / self.profile_steps,
                 "share": e.self_cpu_time_total / total, "calls_per_step": e.count / self.profile_steps}
                for e in top
            ]  # fmt: skip

    def on_validation_start(self, trainer, module) -> None:
        self._validation_start = time.perf_counter()

    def on_validation_end(self, trainer, module) -> None:
        if self.start is not None and not trainer.sanity_checking:
            self.validating += time.perf_counter() - self._validation_start

    def on_train_end(self, trainer, module) -> None:
        elapsed = time.perf_counter() - self.start
        steps = trainer.global_step - self.warmup
        self.result.update(
            steps=steps,
            seconds_per_step=elapsed / steps,
            validation_share=self.validating / elapsed,
            package=str(Path(__import__("globaldiff").__file__).parent),
            threads=torch.get_num_threads(),
        )
        self.output.write_text(json.dumps(self.result, indent=2))


def quickstart_step(steps: int, output: str, workdir: str, profile_steps: int = 0) -> dict:
    """Run the quickstart's generator for ``QUICKSTART_WARMUP + steps`` steps with a
    :class:`StepTimer`; its figures are written to ``output`` (and returned)."""
    from globaldiff.config import load_config
    from globaldiff.training import train

    root = Path(workdir)
    overrides = [
        *QUICKSTART_OVERRIDES,
        f"trainer.max_steps={QUICKSTART_WARMUP + steps}",
        f"paths.root_dir={root}",
        f"paths.cache_dir={root.parent / 'cache'}",  # the corpus, built once for both sides
        "+callbacks.step_timer._target_=training.StepTimer",
        f"+callbacks.step_timer.warmup={QUICKSTART_WARMUP}",
        f"+callbacks.step_timer.output={output}",
        f"+callbacks.step_timer.profile_steps={profile_steps}",
    ]
    train(load_config(overrides, run_dir=root / "run"))
    return json.loads(Path(output).read_text())


def _run_side(src: Path, steps: int, workdir: Path, profile_steps: int = 0) -> dict:
    """:func:`quickstart_step` in a subprocess that imports ``globaldiff`` from ``src``."""
    here = Path(__file__).resolve().parent
    output = workdir / "result.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(src), str(here)])}
    command = [sys.executable, str(Path(__file__).resolve()), "--quickstart-steps", str(steps),
               "--workdir", str(workdir), "--json", str(output),
               "--profile-steps", str(profile_steps)]  # fmt: skip
    done = subprocess.run(command, env=env, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"the run with {src} failed:\n{done.stderr[-4000:]}")
    return json.loads(output.read_text())


def compare(reference: str, steps: int, rounds: int, profile_steps: int = 0) -> dict:
    """Seconds per quickstart step of commit ``reference`` and of this checkout, ``rounds``
    alternating runs each; their step-0 losses must agree to 1e-5 (relative)."""
    with tempfile.TemporaryDirectory(prefix="globaldiff-compare-") as scratch:
        return _compare_in(Path(scratch), reference, steps, rounds, profile_steps)


def _compare_in(scratch: Path, reference: str, steps: int, rounds: int, profile_steps: int) -> dict:
    repo = Path(__file__).resolve().parents[1]
    ref_src = scratch / "ref"
    ref_src.mkdir()
    archive = subprocess.run(
        ["git", "-C", str(repo), "archive", reference, "src"], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(ref_src)], input=archive, check=True)
    sides = {reference: ref_src / "src", "this checkout": repo / "src"}
    runs: dict[str, list[dict]] = {name: [] for name in sides}
    profiles = {}
    if profile_steps:  # a run of its own: the profiler's overhead stays out of the timed rounds
        for name, src in sides.items():
            workdir = scratch / f"profile-{name.replace(' ', '_')}"
            # one step more than profiled: the profiler stops at the start of the next step
            profiles[name] = _run_side(src, profile_steps + 1, workdir, profile_steps)["profile"]
    for round_ in range(rounds):
        for name, src in sides.items():
            workdir = scratch / f"{round_}-{name.replace(' ', '_')}"
            result = _run_side(src, steps, workdir)
            runs[name].append(result)
            print(
                f"  round {round_ + 1} {name:>13}: {1e3 * result['seconds_per_step']:6.1f} ms/step "
                f"(validation {100 * result['validation_share']:.0f}%)",
                flush=True,
            )
    medians = {n: statistics.median(r["seconds_per_step"] for r in rs) for n, rs in runs.items()}
    ref_losses, new_losses = (runs[n][0]["step0_losses"] for n in sides)
    worst = max(
        abs(new_losses[k] - ref_losses[k]) / max(abs(ref_losses[k]), 1e-12) for k in ref_losses
    )
    speedup = medians[reference] / medians["this checkout"]
    print(
        f"quickstart step, {steps} steps x {rounds} rounds: {reference} "
        f"{1e3 * medians[reference]:.1f} ms, this checkout {1e3 * medians['this checkout']:.1f} ms: "
        f"{speedup:.2f}x; step-0 losses agree to {worst:.1e} (goal 1e-5: "
        f"{'met' if worst <= 1e-5 else 'NOT met'})"
    )
    for name, profile in profiles.items():
        print(f"  profile of {name}, {profile_steps} steps (self time per step):")
        for entry in profile:
            print(f"    {entry['op'][:58]:58s} {entry['self_ms_per_step']:7.1f} ms "
                  f"{100 * entry['share']:5.1f}%")  # fmt: skip
    return {"reference": reference, "runs": runs, "median_seconds_per_step": medians,
            "speedup": speedup, "step0_max_relative_difference": worst,
            "profiles": profiles}  # fmt: skip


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
    parser.add_argument(
        "--quickstart-steps", type=int, default=0,
        help="time the quickstart's real generator loop for this many steps (and nothing else)",
    )  # fmt: skip
    parser.add_argument("--compare", metavar="REF", help="also time commit REF, side by side")
    parser.add_argument("--rounds", type=int, default=2, help="alternating runs per side")
    parser.add_argument(
        "--profile-steps", type=int, default=0,
        help="profile this many quickstart steps (torch profiler, first round)",
    )  # fmt: skip
    parser.add_argument("--workdir", help=argparse.SUPPRESS)  # one side of --compare
    args = parser.parse_args(argv)
    if args.quickstart_steps and args.workdir:  # a side of --compare, in its own process
        return quickstart_step(args.quickstart_steps, args.json, args.workdir, args.profile_steps)
    if args.quickstart_steps:
        print(f"quickstart generator loop, on {_machine()}")
        if args.compare:
            result = compare(args.compare, args.quickstart_steps, args.rounds, args.profile_steps)
        else:
            workdir = Path(tempfile.mkdtemp(prefix="globaldiff-step-")) / "this"
            result = _run_side(Path(__file__).resolve().parents[1] / "src",
                               args.quickstart_steps, workdir, args.profile_steps)  # fmt: skip
            print(f"  {1e3 * result['seconds_per_step']:.1f} ms/step "
                  f"(validation {100 * result['validation_share']:.0f}%)")  # fmt: skip
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=2))
        return result

    print(f"training step and generation, on {_machine()}")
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
