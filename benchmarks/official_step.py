"""The authors' whole training step against the project's, side by side, at paper size.

    python benchmarks/official_step.py --reference-python /tmp/offvenv/bin/python \
        --reference-scripts /tmp/GlobalDiff/Scripts [--threads 1] [--rounds 2] [--batch 32]

Times one optimizer step (every loss term, backward, the optimizer) on a batch of ``--batch``
windows of 60 frames with 1024-d audio features, random weights and inputs, of:

- ``reference``: the official training loop's body, ``Scripts/FM/TrainFixedExpressions.py`` from
  ``optimizer.zero_grad()`` to ``optimizer.step()``, read from the file and executed as it stands
  (``.cuda()`` dropped) by ``--reference-python``, a scratch environment with torch, einops,
  positional-encodings, scipy and smplx (its ``SMPLX_Util`` imports smplx). Its network,
  frozen SimpleSpeechModel and frozen MaskedVAE2 / MaskedVAE3 are the official classes at their
  defaults (paper size), Adam 1e-4, ``clip_grad_value_(1.0)``. It runs outside the project, in its
  own process; only its figures come back.
- ``official``: the project's step (``GlobalDiffModule.compute_losses``, backward, the configured
  optimizer, gradient clipping by value) with ``experiment=paper_speaker2 model=official
  model/face=official vae_ckpt_path=official``: the same network, face model and VAEs, ported,
  loaded from stand-ins for the released files in their layout (seeded weights).
- ``paper``: the same with ``experiment=paper_speaker2`` as shipped (``model=paper``: the
  project's network, face branch trained jointly, its own multi-scale VAE for ``L_m``).

Each side runs in its own process, ``--rounds`` times, alternating; each figure is the median of
``--repeats`` steps after 2 warm-up steps. Prints the machine and each side's milliseconds and
ratio to the reference. The goal of the first-run issue: the project's whole step at most 0.7x
the reference's.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path

from official_network import reference_arguments, run_side  # benchmarks/, run as a script

# The reference: the official loop body executed from the file. The loop's first and last lines
# locate it, so a line-number shift in the file does not silently time something else.
_REFERENCE = r"""
import json, random, statistics, sys, textwrap, time
import numpy as np, torch
threads, batch, repeats = map(int, sys.argv[1:4]); scripts = sys.argv[4]
torch.set_num_threads(threads)
sys.path[:0] = [scripts + "/FM", scripts]
import torch.nn.functional as F
from Net import DiffusionDITNetPartsFixedExpressions2PostNorm as MotionModel, SimpleSpeechModel
from Util import axis_angle_to_rotation_6d, rotation_6d_to_matrix
from SMPLXConfig import GetBodyPartIndices
from losses import ReconsLoss
from FK import GFKWraper
from VAE.VAE import MaskedVAE2, MaskedVAE3
from SMPLX_Util import SMPLX_PARENTS
train_file = scripts + "/FM/TrainFixedExpressions.py"
source = open(train_file).read().splitlines()
start = next(i for i, l in enumerate(source) if l.strip() == "optimizer.zero_grad()")
stop = next(i for i, l in enumerate(source) if l.strip() == "optimizer.step()" and i > start)
body = textwrap.dedent("\n".join(source[start:stop + 1])).replace(".cuda()", "")
import ast  # the loss helpers the body calls, from the same file (not its dataset imports)
tree = ast.parse(open(train_file).read())
helpers = [n for n in tree.body if isinstance(n, ast.FunctionDef)
           and n.name in ("SimilarityStructureLoss", "VEL", "ACC")]
namespace = {"torch": torch, "F": F}
exec(compile(ast.Module(body=helpers, type_ignores=[]), train_file, "exec"), namespace)
torch.manual_seed(0); random.seed(0)
vae3 = MaskedVAE3(55 * 6 + 3, pred_logvar=True).requires_grad_(False).eval()
vae2 = MaskedVAE2(55 * 6 + 3, pred_logvar=True).requires_grad_(False).eval()
n_seed = 8
net = MotionModel(n_seed=n_seed, num_person=31)
GFK = GFKWraper()
simple_speech_model = SimpleSpeechModel(feature_dim=512).requires_grad_(False).eval()
optimizer = torch.optim.Adam(net.parameters(), lr=1e-4)
hand_indices = GetBodyPartIndices("hand", "rot6d")
upper_indices = GetBodyPartIndices("upper", "rot6d")
lower_indices = np.concatenate([GetBodyPartIndices("lower", "rot6d"), np.arange(330, 333)])
face_joint_indices = GetBodyPartIndices("face", "rot6d")
face_indices = np.concatenate([face_joint_indices, np.arange(333, 433)])
pose_loss_func, pose_loss_func2 = ReconsLoss(55 * 6, 3), ReconsLoss(55 * 6, 3)
class Args: classifier_free_prob = 0.1
gen = torch.Generator().manual_seed(0)
data = {"poses": 0.3 * torch.randn(batch, 60, 165, generator=gen),
        "pid": torch.randint(1, 31, (batch,), generator=gen),
        "betas": torch.zeros(batch, 300), "hubert": torch.randn(batch, 60, 1024, generator=gen),
        "trans": 0.1 * torch.randn(batch, 60, 3, generator=gen),
        "bone_length": torch.ones(batch, 55), "J": 0.1 * torch.randn(batch, 55, 3, generator=gen)}
scope = {**namespace, **globals(), "args": Args, "data": data}
code = compile(body, train_file + " (the loop body)", "exec")
def step():
    exec(code, scope)
for _ in range(2):
    step()
times = []
for _ in range(repeats):
    t0 = time.perf_counter(); step(); times.append(time.perf_counter() - t0)
print(json.dumps({"ms": 1e3 * statistics.median(times), "lines": [start + 1, stop + 1],
                  "params": sum(p.numel() for p in net.parameters())}))
"""

# The project's step, built from the composed config as globaldiff-train builds it.
_PROJECT = r"""
import json, statistics, sys, time
import torch
side, threads, batch, repeats, clone = sys.argv[1], *map(int, sys.argv[2:5]), sys.argv[5]
torch.set_num_threads(threads)
import importlib.util  # tests/official_files.py by its path: tests/ itself would shadow packages
spec = importlib.util.spec_from_file_location("official_files", clone + "/tests/official_files.py")
official_files = importlib.util.module_from_spec(spec); spec.loader.exec_module(official_files)
write_official_clone = official_files.write_official_clone
from globaldiff.kinematics import Skeleton
from globaldiff.training import build_module, load_config
overrides = ["experiment=paper_speaker2", "print_config=false"]
if side == "official":
    write_official_clone(__import__("pathlib").Path(clone) / "release", audio_dim=1024, face={})
    overrides += ["model=official", "model/face=official", "vae_ckpt_path=official",
                  f"official.repo={clone}/release"]
else:
    overrides += ["vae_ckpt_path=in-memory"]  # attached below
cfg = load_config(overrides, run_dir=clone + "/run")
torch.manual_seed(0)
module = build_module(cfg, audio_dim=1024)
stats = {"motion_mean": torch.zeros(333), "motion_std": torch.ones(333),
         "audio_mean": torch.zeros(1024), "audio_std": torch.ones(1024),
         "expressions_mean": torch.zeros(100), "expressions_std": torch.ones(100)}
module.set_statistics(stats)
if side == "official":
    module._attach_vae(module.hparams.vae_ckpt_path)
else:  # a frozen VAE of model=paper's size stands in for the pretrained one
    from hydra.utils import instantiate
    from globaldiff.lightning.vae_module import MotionVAEModule
    module.attach_vae(MotionVAEModule(instantiate(cfg.model.vae)))
module.train()
optimizers = module.configure_optimizers()
optimizer = optimizers["optimizer"] if isinstance(optimizers, dict) else optimizers
optimizer = optimizer[0] if isinstance(optimizer, (list, tuple)) else optimizer
params = [p for p in module.parameters() if p.requires_grad]
clip = float(cfg.trainer.gradient_clip_val)
gen = torch.Generator().manual_seed(0)
rot = torch.linalg.qr(torch.randn(batch, 60, 55, 3, 3, generator=gen))[0]
rot = rot * torch.linalg.det(rot)[..., None, None].sign()
motion = module.representation.from_local_rotations(rot, 0.1 * torch.randn(batch, 60, 3, generator=gen))
data = {"motion": motion.float(), "audio": torch.randn(batch, 60, 1024, generator=gen),
        "expressions": torch.randn(batch, 60, 100, generator=gen),
        "speaker": torch.randint(1, 31, (batch,), generator=gen),
        "rest_joints": Skeleton.smplx().rest_joints.expand(batch, 55, 3).clone(),
        "index": torch.arange(batch)}
def step():
    optimizer.zero_grad()
    module.compute_losses(data)["loss"].backward()
    torch.nn.utils.clip_grad_value_(params, clip)
    optimizer.step()
for _ in range(2):
    step()
times = []
for _ in range(repeats):
    t0 = time.perf_counter(); step(); times.append(time.perf_counter() - t0)
print(json.dumps({"ms": 1e3 * statistics.median(times),
                  "params": sum(p.numel() for p in module.network.parameters()),
                  "optimizer": type(optimizer).__name__}))
"""


def main() -> None:
    parser = reference_arguments(__doc__.split("\n\n")[0], threads=1, repeats=5)
    parser.add_argument("--sides", nargs="+", default=["reference", "official", "paper"])
    args = parser.parse_args()
    repo = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(repo / "src"))
    import torch

    from globaldiff.utils.machine import describe_machine

    torch.set_num_threads(args.threads)  # what describe_machine reports, as each side runs
    scripts = str(Path(args.reference_scripts).resolve())
    numbers = [str(args.threads), str(args.batch), str(args.repeats)]
    figures: dict[str, list[float]] = {side: [] for side in args.sides}
    print(
        f"whole training step, paper size, batch {args.batch} x 60 frames, 1024-d audio, "
        f"on {describe_machine()}"
    )
    with tempfile.TemporaryDirectory(prefix="globaldiff-official-step-") as scratch:
        (Path(scratch) / "tests").symlink_to(repo / "tests")
        for round_ in range(1, args.rounds + 1):
            for side in args.sides:
                if side == "reference":
                    command = [args.reference_python, "-c", _REFERENCE, *numbers, scripts]
                else:
                    command = [sys.executable, "-c", _PROJECT, side, *numbers, scratch]
                result = run_side(command, args.threads, side)
                figures[side].append(result["ms"])
                extra = f" (loop lines {result['lines']})" if "lines" in result else ""
                print(f"  round {round_} {side:>9}: {result['ms']:8.0f} ms{extra}", flush=True)
    reference = statistics.median(figures["reference"]) if "reference" in figures else None
    for side, values in figures.items():
        median = statistics.median(values)
        ratio = f", {median / reference:.2f}x the reference" if reference else ""
        print(f"{side:>9}: {median:6.0f} ms (median of {len(values)}){ratio}")


if __name__ == "__main__":
    main()
