"""Error accumulation in trained models: each joint's position error against its depth in the tree.

:mod:`.error_accumulation` measures the paper's claim under injected rotation noise. This module
measures it on what trained models produce: on held-out windows, each model generates the window
from the true seed frames, speech and speaker, and each joint's position is compared with the
recording's. Positions are taken relative to the pelvis, so the root's own drift is left out and
what remains is what the kinematic chain adds. Several checkpoints of one label (seeds) give a
per-depth mean with a t-interval over them.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..data.windows import MotionBatch
from ..kinematics import Skeleton
from ..utils import atomic_output

__all__ = [
    "DepthProfile",
    "depth_profiles",
    "generated_joint_errors",
    "held_seed_joint_errors",
    "plot_depth_profiles",
    "write_depth_csv",
]


# The label of the held-seed reference in profiles and plots.
HELD_SEED = "seed held still"


def _pelvis_relative_error(
    true: torch.Tensor, made: torch.Tensor, batch: MotionBatch, representation, seed_frames: int
) -> torch.Tensor:
    """``(B, W - S, 55)`` joint position errors of ``made`` against ``true`` (raw frames
    ``(B, W, 333)``), each pose relative to its own pelvis, after the ``S`` seed frames."""
    skeleton = Skeleton.smplx(batch["rest_joints"][:, None].double())
    true_p = representation.positions(true.double(), skeleton)
    made_p = representation.positions(made.double(), skeleton)
    error = ((made_p - made_p[..., :1, :]) - (true_p - true_p[..., :1, :])).norm(dim=-1)
    return error[:, seed_frames:]


def _mean_over_frames(errors: Iterable[torch.Tensor]) -> np.ndarray:
    total, count = None, 0
    for error in errors:
        summed = error.sum(dim=(0, 1))
        total = summed if total is None else total + summed
        count += error.shape[0] * error.shape[1]
    if total is None:
        raise ValueError("no windows to analyse")
    return (total / count).numpy()


@torch.no_grad()
def generated_joint_errors(
    module, batches: Iterable[MotionBatch], seed: int = 0, precision: str = "32"
) -> np.ndarray:
    """Mean pelvis-relative position error per joint ``(55,)`` in metres of ``module``'s windows.

    ``module`` is a :class:`~globaldiff.lightning.GlobalDiffModule`; each batch holds whole
    windows (``motion (B, W, 333)`` raw, in the module's representation, with its ``seed``,
    ``audio``, ``speaker`` and ``rest_joints``). Each window is generated as one window from its
    true seed (``generate`` with ``window=W``), and the error is averaged over the frames after the
    seed and over the windows.
    """
    frames = int(module.hparams.seed_frames)

    def errors():
        for k, batch in enumerate(batches):
            motion = batch["motion"].float()
            out = module.generate(
                batch["audio"].float(), batch["speaker"], seed_motion=batch["seed"].float(),
                window=motion.shape[1], seed=seed + k, precision=precision,
            )  # fmt: skip
            yield _pelvis_relative_error(
                motion, out["motion"], batch, module.representation, frames
            )

    return _mean_over_frames(errors())


@torch.no_grad()
def held_seed_joint_errors(
    batches: Iterable[MotionBatch], representation, seed_frames: int
) -> np.ndarray:
    """The same errors as :func:`generated_joint_errors` for a window that holds its last seed
    frame still: the reference of a model that does not move (``(55,)`` metres)."""

    def errors():
        for batch in batches:
            motion = batch["motion"].double()
            held = motion[:, seed_frames - 1 : seed_frames].expand_as(motion)
            yield _pelvis_relative_error(motion, held, batch, representation, seed_frames)

    return _mean_over_frames(errors())


@dataclass(frozen=True)
class DepthProfile:
    """One label's per-depth position error over its checkpoints (seeds)."""

    label: str
    depth: np.ndarray  # (D,) tree depths 0..D-1
    mean: np.ndarray  # (D,) mean over checkpoints of the per-depth mean over joints
    low: np.ndarray  # (D,) 95% t-interval over checkpoints (mean where only one)
    high: np.ndarray
    checkpoints: int
    per_joint: np.ndarray  # (N, 55) each checkpoint's per-joint errors


def depth_profiles(
    errors: Mapping[str, Sequence[np.ndarray]], depth: Sequence[int] | None = None
) -> list[DepthProfile]:
    """Per-depth means with 95% t-intervals over each label's checkpoints.

    ``errors`` maps a label to one ``(55,)`` per-joint error array per checkpoint (seed);
    ``depth`` is each joint's depth (default: SMPL-X's tree).
    """
    from scipy import stats

    depth = np.asarray(depth if depth is not None else Skeleton.smplx().depth)
    levels = np.arange(int(depth.max()) + 1)
    profiles = []
    for label, arrays in errors.items():
        per_joint = np.stack([np.asarray(a, dtype=float) for a in arrays])
        by_depth = np.stack([per_joint[:, depth == d].mean(axis=1) for d in levels], axis=1)
        mean = by_depth.mean(axis=0)
        n = by_depth.shape[0]
        if n > 1:
            half = stats.t.ppf(0.975, n - 1) * by_depth.std(axis=0, ddof=1) / np.sqrt(n)
        else:
            half = np.zeros_like(mean)
        profiles.append(DepthProfile(label, levels, mean, mean - half, mean + half, n, per_joint))
    return profiles


def write_depth_csv(profiles: Sequence[DepthProfile], path: str | Path) -> Path:
    """``label, depth, mean_error_m, ci_low_m, ci_high_m, checkpoints`` per label and depth."""
    path = Path(path)
    with atomic_output(path) as tmp, tmp.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(("label", "depth", "mean_error_m", "ci_low_m", "ci_high_m", "checkpoints"))
        for p in profiles:
            for d, m, lo, hi in zip(p.depth, p.mean, p.low, p.high, strict=True):
                writer.writerow(
                    (p.label, int(d), f"{m:.6g}", f"{lo:.6g}", f"{hi:.6g}", p.checkpoints)
                )
    return path


def plot_depth_profiles(
    profiles: Sequence[DepthProfile], path: str | Path, title: str = ""
) -> Path:
    """Position error against tree depth, one line per label with its interval band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for p in profiles:
        cm = 100 * p.mean
        if p.label == HELD_SEED:
            ax.plot(p.depth, cm, color="grey", ls="--", label=p.label)
            continue
        ax.plot(p.depth, cm, marker="o", label=f"{p.label} (n={p.checkpoints})")
        if p.checkpoints > 1:
            ax.fill_between(p.depth, 100 * p.low, 100 * p.high, alpha=0.2)
    ax.set(xlabel="depth in the SMPL-X tree (0: pelvis)", ylabel="position error vs recording (cm)")
    ax.set_title(title or "generated motion: pelvis-relative joint error by depth", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=130)
    plt.close(fig)
    return path
