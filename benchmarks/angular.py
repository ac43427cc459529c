"""Cost of the angular-matrix loss (L_s) as the skeleton grows, and two cheaper variants.

    python benchmarks/angular.py [--joints 55 110 220] [--batch 16] [--frames 60] [--repeats 20]
                                 [--device cpu|cuda] [--json F]

For each joint count J a random kinematic tree of J joints (J-1 bones) is synthesised, and the
loss is timed forward+backward the way training computes it: bone directions from global
rotations (``Skeleton.bone_directions``), the (J-1) x (J-1) cosine matrix (``angular_matrix``),
L1 against the target's matrix (computed without a graph, as for the ground truth in training).
The paper notes the term is quadratic in J; this reports the time ratio to the smallest J, the
size of one (B, T, J-1, J-1) float32 matrix, and two cheaper variants:

* exact Frobenius variant via 3x3 Grams: for unit rows, the squared Frobenius (L2) distance
  ``||A A^T - B B^T||^2 = ||A^T A||^2 + ||B^T B||^2 - 2 ||A^T B||^2`` needs only 3x3 Gram
  matrices, O(J) instead of O(J^2). It is exact, but it is an L2 loss, not the paper's L1; its
  time is compared with the same L2 computed from the full matrices, and its value checked
  against a float64 reference (the Gram form subtracts large terms, so float32 loses digits).
* sampled-pairs L1: ``4 J`` random bone pairs per frame instead of all (J-1)^2; an unbiased
  estimate of the L1 value, reported with its relative error to the full L1.

Finally one full training step at the small size with every constraint on (which includes this
loss at J=55) is timed at the same batch size, to say whether the angular term dominates a step.
Predictions are the targets rotated by about 0.2 rad per joint, so values are in the range
training sees late on. Weights and data are random: costs do not depend on them.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

import torch
import torch.nn.functional as F

from globaldiff.kinematics import (
    Skeleton,
    angular_matrix,
    axis_angle_to_matrix,
    random_rotation_matrix,
)

# The sibling scripts are not a package: make them importable however this file was loaded.
if str(Path(__file__).resolve().parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
from kinematics import _median_times
from training import training_step_ms

TRAINING_FRAMES = 60  # benchmarks/training.py always trains on 60-frame windows
DOMINATES = 0.5  # "dominates" = more than half of a training step


def random_skeleton(joints: int, seed: int = 0) -> Skeleton:
    """A random tree of ``joints`` joints (each parent drawn among the earlier joints), rest joints
    offset 5-15 cm from their parents."""
    gen = torch.Generator().manual_seed(seed)
    parents = [-1] + [int(torch.randint(0, k, (1,), generator=gen)) for k in range(1, joints)]
    offsets = 0.1 * F.normalize(torch.randn(joints, 3, generator=gen), dim=-1)
    offsets = offsets * (0.5 + torch.rand(joints, 1, generator=gen))
    rest = torch.zeros(joints, 3)
    for k in range(1, joints):
        rest[k] = rest[parents[k]] + offsets[k]
    return Skeleton(parents, rest)


def _rotations(
    batch: int, frames: int, joints: int, device: torch.device
) -> tuple[torch.Tensor, torch.Tensor]:
    """Target global rotations and predictions = targets rotated by ~0.2 rad about random axes."""
    gen = torch.Generator().manual_seed(1)
    target = random_rotation_matrix(batch, frames, joints, generator=gen)
    perturbation = axis_angle_to_matrix(0.2 * torch.randn(batch, frames, joints, 3, generator=gen))
    return (perturbation @ target).to(device), target.to(device)


def full_l1(pred_dirs: torch.Tensor, target_dirs: torch.Tensor) -> torch.Tensor:
    """The paper's L_s (as ``AngularMatrixLoss``): L1 between the full cosine matrices."""
    return F.l1_loss(angular_matrix(pred_dirs), angular_matrix(target_dirs))


def full_l2(pred_dirs: torch.Tensor, target_dirs: torch.Tensor) -> torch.Tensor:
    """Squared Frobenius distance of the full cosine matrices, as a mean over the entries."""
    return F.mse_loss(angular_matrix(pred_dirs), angular_matrix(target_dirs))


def gram_l2(pred_dirs: torch.Tensor, target_dirs: torch.Tensor) -> torch.Tensor:
    """:func:`full_l2` exactly, through 3x3 Gram matrices: O(J) per frame instead of O(J^2).

    ``||A A^T - B B^T||_F^2 = tr(A A^T A A^T) + tr(B B^T B B^T) - 2 tr(A A^T B B^T)``
    ``= ||A^T A||_F^2 + ||B^T B||_F^2 - 2 ||A^T B||_F^2`` (cyclic trace), divided by the number of
    entries, (J-1)^2, to be the same mean as ``F.mse_loss``.
    """
    a, b = pred_dirs, target_dirs
    a_t = a.transpose(-1, -2)
    per_frame = (
        (a_t @ a).square().sum((-1, -2))
        + (b.transpose(-1, -2) @ b).square().sum((-1, -2))
        - 2 * (a_t @ b).square().sum((-1, -2))
    )
    return per_frame.mean() / a.shape[-2] ** 2


def sampled_l1(
    pred_dirs: torch.Tensor, target_dirs: torch.Tensor, pairs: int, generator: torch.Generator
) -> torch.Tensor:
    """L1 over ``pairs`` bone pairs drawn uniformly per frame (with the diagonal, as the full mean
    has it), so the expectation is the full L1."""
    *lead, bones, _ = pred_dirs.shape
    # drawn where the directions live: a host-to-device copy per call would be timed too
    index = torch.randint(0, bones, (2, *lead, pairs), generator=generator, device=pred_dirs.device)
    index = index[..., None].expand(2, *lead, pairs, 3)

    def cosines(dirs: torch.Tensor) -> torch.Tensor:
        return (dirs.gather(-2, index[0]) * dirs.gather(-2, index[1])).sum(-1)

    return F.l1_loss(cosines(pred_dirs), cosines(target_dirs))


def _case(
    joints: int, batch: int, frames: int, repeats: int, device: torch.device, timings: bool = True
) -> dict:
    skeleton = random_skeleton(joints)
    skeleton.rest_joints = skeleton.rest_joints.to(device)
    rot_pred, rot_target = _rotations(batch, frames, joints, device)
    pairs = 4 * joints
    gen = torch.Generator(device=device).manual_seed(2)

    def step(loss_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]) -> Callable[[], None]:
        def run() -> None:
            rot = rot_pred.detach().requires_grad_(True)
            with torch.no_grad():  # the ground truth needs no graph, as in training
                target_dirs = skeleton.bone_directions(rot_target)
            loss_fn(skeleton.bone_directions(rot), target_dirs).backward()

        return run

    def directions_only() -> None:  # the O(J) part every variant shares
        rot = rot_pred.detach().requires_grad_(True)
        skeleton.bone_directions(rot).sum().backward()

    fns = {
        "full_l1": step(full_l1),
        "bone_directions": directions_only,
        "frobenius_full": step(full_l2),
        "frobenius_gram": step(gram_l2),
        "sampled_l1": step(lambda p, t: sampled_l1(p, t, pairs, gen)),
    }
    if not timings:
        fns = {"full_l1": fns["full_l1"]}
    seconds = _median_times(fns, repeats, device)
    ms = {name: 1e3 * value for name, value in seconds.items()}
    figures: dict = {"joints": joints, "bones": joints - 1, "full_l1_ms": ms["full_l1"]}
    if not timings:
        return figures

    with torch.no_grad():
        pred_dirs = skeleton.bone_directions(rot_pred)
        target_dirs = skeleton.bone_directions(rot_target)
        l1 = full_l1(pred_dirs, target_dirs).item()
        reference_l2 = full_l2(pred_dirs.double(), target_dirs.double()).item()
        gram = gram_l2(pred_dirs, target_dirs).item()
        full32 = full_l2(pred_dirs, target_dirs).item()
        # mean over a few draws: one draw's error depends on the luck of that draw
        draws = [sampled_l1(pred_dirs, target_dirs, pairs, gen).item() for _ in range(5)]
    matrix_bytes = batch * frames * (joints - 1) ** 2 * 4  # one float32 matrix; MB = 2^20 bytes
    figures.update(
        {
            "matrix_mb": matrix_bytes / 2**20,
            "bone_directions_ms": ms["bone_directions"],
            "full_l1_value": l1,
            "frobenius_full_ms": ms["frobenius_full"],
            "frobenius_gram_ms": ms["frobenius_gram"],
            "gram_speedup_over_full_l1": ms["full_l1"] / ms["frobenius_gram"],
            "gram_speedup_over_full_l2": ms["frobenius_full"] / ms["frobenius_gram"],
            "gram_faster": ms["frobenius_gram"] < ms["full_l1"],
            "gram_rel_error": abs(gram - reference_l2) / reference_l2,
            "full_l2_float32_rel_error": abs(full32 - reference_l2) / reference_l2,
            "sampled_pairs_per_frame": pairs,
            "sampled_l1_ms": ms["sampled_l1"],
            "sampled_speedup_over_full_l1": ms["full_l1"] / ms["sampled_l1"],
            "sampled_faster": ms["sampled_l1"] < ms["full_l1"],
            "sampled_rel_error": sum(abs(d - l1) for d in draws) / len(draws) / l1,
        }
    )
    if device.type == "cuda":  # measured, not just the analytic size of one matrix
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats(device)
        base = torch.cuda.memory_allocated(device)
        fns["full_l1"]()
        torch.cuda.synchronize()
        figures["cuda_peak_mb"] = (torch.cuda.max_memory_allocated(device) - base) / 2**20
    return figures


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--joints", type=int, nargs="+", default=[55, 110, 220])
    parser.add_argument("--batch", type=int, default=16, help="windows per batch")
    parser.add_argument("--frames", type=int, default=60, help="frames per window")
    parser.add_argument("--repeats", type=int, default=20, help="timed calls per variant")
    parser.add_argument(
        "--step-steps", type=int, default=3, help="timed training steps for the comparison"
    )
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    if min(args.joints) < 2:
        parser.error("--joints: a skeleton needs at least 2 joints (one bone)")

    device = torch.device(args.device)
    joints = sorted(set(args.joints))
    print(
        f"angular-matrix loss forward+backward, {args.batch} windows x {args.frames} frames, "
        f"float32, {device}, {torch.get_num_threads()} threads, torch {torch.__version__}"
    )
    per_joints = {str(j): _case(j, args.batch, args.frames, args.repeats, device) for j in joints}
    reference = per_joints[str(joints[0])]
    for figures in per_joints.values():
        figures["ratio_to_reference"] = figures["full_l1_ms"] / reference["full_l1_ms"]
        # what a purely quadratic cost would give, for comparison with the measured ratio
        figures["quadratic_ratio"] = (figures["bones"] / reference["bones"]) ** 2

    # The training step trains SMPL-X (55 joints) on 60-frame windows: time the loss there too.
    if args.frames == TRAINING_FRAMES and "55" in per_joints:
        angular_55 = per_joints["55"]["full_l1_ms"]
    else:
        angular_55 = _case(55, args.batch, TRAINING_FRAMES, args.repeats, device, False)
        angular_55 = angular_55["full_l1_ms"]
    step = training_step_ms("small", True, args.batch, args.step_steps)
    share = angular_55 / step

    result = {
        "device": str(device),
        "batch": args.batch,
        "frames": args.frames,
        "repeats": args.repeats,
        "threads": torch.get_num_threads(),
        "reference_joints": joints[0],
        "per_joints": per_joints,
        "training_step": {
            "size": "small",
            "all_constraints": True,
            "batch": args.batch,
            "frames": TRAINING_FRAMES,
            "step_ms": step,
            "angular_55_ms": angular_55,
            "angular_share_of_step": share,
            "angular_dominates": share > DOMINATES,
        },
    }
    for key, f in per_joints.items():
        print(
            f"  J={key:>4} ({f['bones']} bones)  matrix {f['matrix_mb']:7.1f} MB  "
            f"full L1 {f['full_l1_ms']:8.2f} ms ({f['ratio_to_reference']:5.2f}x J={joints[0]}, "
            f"quadratic {f['quadratic_ratio']:5.2f}x)  bone directions alone "
            f"{f['bone_directions_ms']:6.2f} ms"
        )
        print(
            f"           exact Frobenius variant via 3x3 Grams {f['frobenius_gram_ms']:8.2f} ms "
            f"({f['gram_speedup_over_full_l1']:.2f}x vs full L1, "
            f"{f['gram_speedup_over_full_l2']:.2f}x vs full-matrix L2, "
            f"{'faster' if f['gram_faster'] else 'NOT faster'}; float32 rel. error "
            f"{f['gram_rel_error']:.1e}, full-matrix L2 {f['full_l2_float32_rel_error']:.1e})"
        )
        print(
            f"           sampled L1, {f['sampled_pairs_per_frame']} pairs/frame  "
            f"{f['sampled_l1_ms']:8.2f} ms ({f['sampled_speedup_over_full_l1']:.2f}x, "
            f"{'faster' if f['sampled_faster'] else 'NOT faster'}; rel. error to full L1 "
            f"{100 * f['sampled_rel_error']:.2f}%)"
        )
    print(
        f"  training step, small, all constraints, batch {args.batch}: {step:8.1f} ms; angular "
        f"loss at J=55 {angular_55:.2f} ms = {100 * share:.1f}% of it "
        f"({'dominates' if share > DOMINATES else 'does not dominate'})"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
