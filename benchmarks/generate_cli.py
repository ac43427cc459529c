"""Real-time factor of ``globaldiff-generate`` measured from outside, as whole processes.

    python benchmarks/generate_cli.py [--model paper|small] [--seconds 10 70]
                                      [--precision auto 32 bf16] [--json F]

A generator checkpoint of the given size (random weights, librosa features, default settings: the
official sampler, filter and joins) is written to a temporary folder, with two speech-like files of
the given lengths. For each precision, ``globaldiff-generate ckpt_path=... audio=<file> speaker=2
render=false precision=<p>`` runs once per file as its own process; the start-up (Python, imports,
checkpoint loading, feature extraction of the first second) cancels out of

    RTF = (wall(long) - wall(short)) / (seconds(long) - seconds(short)).

``auto`` is the CLI's default: bf16 where the CPU has bf16 matrix units (AVX512-BF16 or AMX).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import soundfile as sf
import torch

from globaldiff.data.audio import LibrosaFeatures
from globaldiff.kinematics import Skeleton
from globaldiff.lightning import GlobalDiffModule
from globaldiff.losses import ConstraintLosses
from globaldiff.models import FaceTransformer, TwoStreamFlowNet

SIZES = {
    "paper": ({"width": 384, "depth": 6, "heads": 8}, {"width": 256, "depth": 2, "heads": 4}),
    "small": ({"width": 128, "depth": 2, "heads": 4}, {"width": 128, "depth": 1, "heads": 4}),
}


def write_checkpoint(path: Path, model: str) -> None:
    torch.manual_seed(0)
    audio_config = {"_target_": "globaldiff.data.audio.LibrosaFeatures", "fps": 30}
    audio_dim = LibrosaFeatures(fps=30).dim
    generator, face = SIZES[model]
    module = GlobalDiffModule(
        TwoStreamFlowNet(audio_dim, **generator), FaceTransformer(audio_dim, **face),
        ConstraintLosses(latent=0), audio_config=audio_config,
    )  # fmt: skip
    module.speaker_rest_joints = {2: Skeleton.smplx().rest_joints.numpy()}
    checkpoint = {
        "state_dict": module.state_dict(),
        "hyper_parameters": dict(module.hparams),
        "pytorch-lightning_version": __import__("lightning").__version__,
    }
    module.on_save_checkpoint(checkpoint)
    torch.save(checkpoint, path)


def speech_like(seconds: float, rate: int = 16000) -> np.ndarray:
    """Syllable-rate amplitude-modulated harmonics with noise: loud enough, never silent."""
    t = np.arange(round(seconds * rate)) / rate
    pitch = 120 + 20 * np.sin(2 * np.pi * 0.3 * t)
    voice = sum(np.sin(2 * np.pi * k * np.cumsum(pitch) / rate) / k for k in range(1, 6))
    envelope = 0.5 + 0.5 * np.sin(2 * np.pi * 4.0 * t) ** 2
    noise = np.random.default_rng(0).normal(0, 0.02, t.shape)
    return (0.2 * envelope * voice + noise).astype(np.float32)


def run(checkpoint: Path, wav: Path, out: Path, precision: str) -> float:
    command = [
        sys.executable, "-m", "globaldiff.cli.generate", f"ckpt_path={checkpoint}",
        f"audio={wav}", "speaker=2", "render=false", f"precision={precision}",
        f"out_dir={out}", f"hydra.run.dir={out}/hydra", "progress=false",
    ]  # fmt: skip
    start = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True, text=True)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> dict | list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", choices=sorted(SIZES), default="paper")
    parser.add_argument("--seconds", type=float, nargs=2, default=[10.0, 70.0])
    parser.add_argument("--precision", nargs="+", default=["auto", "32", "bf16"])
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    short, long = sorted(args.seconds)
    result = {"model": args.model, "seconds": [short, long], "threads": torch.get_num_threads()}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        checkpoint = tmp / "generator.ckpt"
        write_checkpoint(checkpoint, args.model)
        wavs = {}
        for seconds in (short, long):
            wavs[seconds] = tmp / f"speech_{seconds:g}s.wav"
            sf.write(wavs[seconds], speech_like(seconds), 16000)
        for precision in args.precision:
            walls = {s: run(checkpoint, wavs[s], tmp / precision, precision) for s in (short, long)}
            rtf = (walls[long] - walls[short]) / (long - short)
            result[precision] = {"wall_seconds": walls, "rtf": rtf}
            print(
                f"{args.model} precision={precision}: {walls[short]:.1f} s ({short:g} s audio), "
                f"{walls[long]:.1f} s ({long:g} s audio) -> RTF {rtf:.3f} ({1 / rtf:.1f}x real time)",
                flush=True,
            )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
