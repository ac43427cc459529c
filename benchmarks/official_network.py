"""The authors' generator network against its port and the project's network, side by side.

    python benchmarks/official_network.py --reference-python /tmp/offvenv/bin/python \
        --reference-scripts /tmp/GlobalDiff/Scripts [--threads 2] [--rounds 2] [--batch 32]

Times one forward and backward pass (the training step's network part: mean-square of the output,
backward) at paper size (width 384, 6 blocks per stream, 1024-d audio, windows of 60 frames) of:

- ``reference``: ``DiffusionDITNetPartsFixedExpressions2PostNorm`` of the official repository
  (``Scripts/FM/Net.py``), imported from ``--reference-scripts`` by ``--reference-python`` (a
  scratch environment with torch, einops and positional-encodings): the reference runs outside the
  project, in its own process, and only its figures come back;
- ``port``: ``globaldiff.models.official.OfficialPartsNet`` (``model=official``), the same
  architecture;
- ``project``: ``globaldiff.models.generator.TwoStreamFlowNet`` (``model=paper``).

Each side runs in its own process, ``--rounds`` times, alternating; each figure is the median of
``--repeats`` passes after 2 warm-up passes, all on random weights and inputs. Prints the machine,
each side's parameters and milliseconds, and the ratios to the reference.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

_TIMING = r"""
import json, statistics, sys, time
import numpy as np, torch
side, threads, batch, repeats, width, depth = sys.argv[1], *map(int, sys.argv[2:7])
frames = 60
torch.set_num_threads(threads)
torch.manual_seed(0)
x = torch.randn(batch, frames, 333); t = torch.rand(batch)
audio = torch.randn(batch, frames, 1024); seed = torch.randn(batch, frames, 333)
speaker = torch.randint(1, 31, (batch,)); expressions = torch.randn(batch, frames, 100)
if side == "reference":
    scripts = sys.argv[7]
    sys.path[:0] = [scripts + "/FM", scripts]
    from Net import DiffusionDITNetPartsFixedExpressions2PostNorm
    from SMPLXConfig import GetBodyPartIndices as parts
    net = DiffusionDITNetPartsFixedExpressions2PostNorm(hidden_size=width, num_layers=depth)
    kwargs = dict(
        hand_indices=parts("hand", "rot6d"), upper_indices=parts("upper", "rot6d"),
        lower_indices=np.concatenate([parts("lower", "rot6d"), np.arange(330, 333)]),
        face_indices=None, face_joint_indices=parts("face", "rot6d"), pid=speaker,
        seed_poses=seed, hubert=audio, expressions=expressions,
    )
    run = lambda: net(x, t, **kwargs)
else:
    from globaldiff.models import OfficialPartsNet, TwoStreamFlowNet
    if side == "port":
        net = OfficialPartsNet(width=width, depth=depth)
    else:
        net = TwoStreamFlowNet(1024, width=width, depth=depth, heads=8)
    run = lambda: net(x, t, audio, speaker, seed[:, :8], None, expressions)
def step():
    run().square().mean().backward()
for _ in range(2):
    step()
times = []
for _ in range(repeats):
    start = time.perf_counter(); step(); times.append(time.perf_counter() - start)
print(json.dumps({"ms": 1e3 * statistics.median(times),
                  "params": sum(p.numel() for p in net.parameters())}))
"""


def run_side(command: list[str], threads: int, side: str) -> dict:
    """Run one side in its own process at ``threads`` threads; its last stdout line is JSON."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    done = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
    if done.returncode != 0:
        raise SystemExit(f"the {side} side failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def reference_arguments(description: str, threads: int, repeats: int) -> argparse.ArgumentParser:
    """The options every side-by-side benchmark against the official code takes."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--reference-python", required=True)
    parser.add_argument("--reference-scripts", required=True, help="the official Scripts/ folder")
    parser.add_argument("--threads", type=int, default=threads)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=repeats)
    return parser


def _run(python: str, side: str, args: argparse.Namespace) -> dict:
    numbers = (args.threads, args.batch, args.repeats, args.width, args.depth)
    command = [python, "-c", _TIMING, side, *map(str, numbers)]
    if side == "reference":
        command.append(str(Path(args.reference_scripts).resolve()))
    return run_side(command, args.threads, side)


def main() -> None:
    parser = reference_arguments(__doc__.split("\n\n")[0], threads=2, repeats=6)
    parser.add_argument("--width", type=int, default=384, help="per stream (official: 384)")
    parser.add_argument("--depth", type=int, default=6, help="blocks per stream (official: 6)")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
    import torch

    from globaldiff.utils.machine import describe_machine

    torch.set_num_threads(args.threads)  # what describe_machine reports, as each side runs

    sides = {"reference": args.reference_python, "port": sys.executable, "project": sys.executable}
    figures: dict[str, list[float]] = {side: [] for side in sides}
    params = {}
    paper = (args.width, args.depth) == (384, 6)
    size = "paper size" if paper else f"width {args.width}, depth {args.depth}"
    print(f"forward + backward, {size}, batch {args.batch} x 60 frames, on {describe_machine()}")
    for round_ in range(1, args.rounds + 1):
        for side, python in sides.items():
            result = _run(python, side, args)
            figures[side].append(result["ms"])
            params[side] = result["params"]
            print(f"  round {round_} {side:>9}: {result['ms']:8.0f} ms")
    reference = statistics.median(figures["reference"])
    for side in sides:
        median = statistics.median(figures[side])
        print(
            f"{side:>9}: {params[side] / 1e6:5.1f} M parameters, {median:6.0f} ms "
            f"(median of {args.rounds}), {median / reference:.2f}x the reference"
        )


if __name__ == "__main__":
    main()
