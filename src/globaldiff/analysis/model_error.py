"""Error accumulation in trained models: each joint's position error against its depth in the tree.

:mod:`.error_accumulation` measures the paper's claim under injected rotation noise. This module
measures it on what trained models produce: on held-out windows, each model generates the window
from the true seed frames, speech and speaker, and each joint's position is compared with the
recording's. Positions are taken relative to the pelvis, so the root's own drift is left out and
what remains is what the kinematic chain adds. Several checkpoints of one label (seeds) give a
per-depth mean with a t-interval over them.

The same windows are also measured at each level the paper's multi-level constraints act on
(:class:`LevelErrors`): joint positions (L_pos), the six virtual anchors of each joint, which carry
its orientation (L_j), the bone-pair cosine matrix (L_s), and the joints' global rotations. A
term that works should lower its own level's error; whether that shows in FGD is the table's
question. (L_m's level, the VAE's latents, is not measured here.) These are generative samples
against one recording, not reconstructions, so part of every error is legitimate variety: compare
rows, and the reference of a model that does not move (:data:`HELD_SEED`).
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from itertools import pairwise
from pathlib import Path

import numpy as np
import torch

from ..data.windows import MotionBatch
from ..kinematics import Skeleton, geodesic_angle
from ..losses import MotionGeometry
from ..utils import atomic_output

__all__ = [
    "LEVELS",
    "DepthProfile",
    "LevelErrors",
    "LevelStep",
    "LevelSummary",
    "depth_profiles",
    "generated_joint_errors",
    "generated_level_errors",
    "held_seed_joint_errors",
    "held_seed_level_errors",
    "level_steps",
    "level_summaries",
    "motion_level_errors",
    "plot_depth_profiles",
    "write_depth_csv",
    "write_level_steps_csv",
    "write_levels_csv",
]


# The label of the held-seed reference in profiles and plots.
HELD_SEED = "seed held still"


# (field of LevelErrors, name, unit) of each level, in the order tables show them.
LEVELS = (
    ("joints_m", "joint position", "m"),
    ("anchors_m", "anchor position", "m"),
    ("angular_l1", "bone-pair cosine", "L1"),
    ("rotation_deg", "global rotation", "deg"),
)


@dataclass(frozen=True)
class LevelErrors:
    """One model's errors at each constraint level, means over the frames after the seed and over
    the windows: ``joints_m`` ``(55,)`` each joint's pelvis-relative position error (metres; the
    level of L_pos), ``anchors_m`` the pelvis-relative error of the 6 virtual anchors of every
    joint (metres; L_j), ``angular_l1`` the mean absolute difference of the 54 x 54 bone-pair
    cosines (L_s), ``rotation_deg`` the mean geodesic angle between the joints' global rotations
    (degrees)."""

    joints_m: np.ndarray
    anchors_m: float
    angular_l1: float
    rotation_deg: float

    def level(self, name: str) -> float:
        """The scalar of one of :data:`LEVELS`' fields (``joints_m``: the mean over joints)."""
        value = getattr(self, name)
        return float(np.mean(value)) if name == "joints_m" else float(value)


def _frame_errors(
    true: torch.Tensor,
    made: torch.Tensor,
    rest_joints: torch.Tensor,
    representation,
    seed_frames: int,
    anchor_distance: float = 0.05,
) -> tuple[torch.Tensor, ...]:
    """Per frame after the ``S`` seed frames of raw frames ``(B, W, 333)`` on ``rest_joints``
    ``(B, 55, 3)``: joint errors ``(B, W - S, 55)``, then the anchor, cosine and rotation errors,
    each ``(B, W - S)`` (the frame's mean over its points / pairs / joints)."""
    rest = rest_joints.double()
    truth = MotionGeometry(true.double(), rest, representation, anchor_distance)
    sample = MotionGeometry(made.double(), rest, representation, anchor_distance)
    true_root, made_root = truth.positions[..., :1, :], sample.positions[..., :1, :]
    joints = ((sample.positions - made_root) - (truth.positions - true_root)).norm(dim=-1)
    anchors = (sample.anchors - made_root[..., None, :]) - (truth.anchors - true_root[..., None, :])
    angular = (sample.angular - truth.angular).abs().mean(dim=(-1, -2))
    rotation = geodesic_angle(sample.global_rotations, truth.global_rotations).mean(dim=-1)
    after = slice(seed_frames, None)
    return (
        joints[:, after],
        anchors.norm(dim=-1).mean(dim=(-1, -2))[:, after],
        angular[:, after],
        torch.rad2deg(rotation)[:, after],
    )


def _mean_levels(errors: Iterable[tuple[torch.Tensor, ...]]) -> LevelErrors:
    totals: list[torch.Tensor] | None = None
    count = 0
    for batch_errors in errors:
        summed = [e.sum(dim=(0, 1)) for e in batch_errors]
        totals = summed if totals is None else [t + s for t, s in zip(totals, summed, strict=True)]
        count += batch_errors[0].shape[0] * batch_errors[0].shape[1]
    if totals is None or count == 0:
        raise ValueError("no windows to analyse")
    joints, anchors, angular, rotation = (t / count for t in totals)
    return LevelErrors(joints.numpy(), float(anchors), float(angular), float(rotation))


def motion_level_errors(
    true: torch.Tensor,
    made: torch.Tensor,
    rest_joints: torch.Tensor,
    representation,
    seed_frames: int = 0,
) -> LevelErrors:
    """:class:`LevelErrors` of raw frames ``made`` against ``true`` (both ``(B, W, 333)`` in
    ``representation``, on per-window ``rest_joints`` ``(B, 55, 3)``), after ``seed_frames``."""
    return _mean_levels([_frame_errors(true, made, rest_joints, representation, seed_frames)])


@torch.no_grad()
def generated_level_errors(
    module, batches: Iterable[MotionBatch], seed: int = 0, precision: str = "32"
) -> LevelErrors:
    """:class:`LevelErrors` of ``module``'s windows against the recordings.

    ``module`` is a :class:`~globaldiff.lightning.GlobalDiffModule`; each batch holds whole
    windows (``motion (B, W, 333)`` raw, in the module's representation, with its ``seed``,
    ``audio``, ``speaker`` and ``rest_joints``). Each window is generated as one window from its
    true seed (``generate`` with ``window=W``), and the errors are averaged over the frames after
    the seed and over the windows.
    """
    frames = int(module.hparams.seed_frames)

    def errors():
        for k, batch in enumerate(batches):
            motion = batch["motion"].float()
            out = module.generate(
                batch["audio"].float(), batch["speaker"], seed_motion=batch["seed"].float(),
                window=motion.shape[1], seed=seed + k, precision=precision,
            )  # fmt: skip
            yield _frame_errors(
                motion, out["motion"], batch["rest_joints"], module.representation, frames
            )

    return _mean_levels(errors())


def generated_joint_errors(
    module, batches: Iterable[MotionBatch], seed: int = 0, precision: str = "32"
) -> np.ndarray:
    """Mean pelvis-relative position error per joint ``(55,)`` in metres of ``module``'s windows
    (:func:`generated_level_errors`' ``joints_m``)."""
    return generated_level_errors(module, batches, seed, precision).joints_m


@torch.no_grad()
def held_seed_level_errors(
    batches: Iterable[MotionBatch], representation, seed_frames: int
) -> LevelErrors:
    """The same errors as :func:`generated_level_errors` for a window that holds its last seed
    frame still: the reference of a model that does not move."""

    def errors():
        for batch in batches:
            motion = batch["motion"].double()
            held = motion[:, seed_frames - 1 : seed_frames].expand_as(motion)
            yield _frame_errors(motion, held, batch["rest_joints"], representation, seed_frames)

    return _mean_levels(errors())


def held_seed_joint_errors(
    batches: Iterable[MotionBatch], representation, seed_frames: int
) -> np.ndarray:
    """:func:`held_seed_level_errors`' per-joint position errors ``(55,)`` (metres)."""
    return held_seed_level_errors(batches, representation, seed_frames).joints_m


@dataclass(frozen=True)
class LevelSummary:
    """One label's error at one level (:data:`LEVELS`) over its checkpoints: the mean, its 95%
    t-interval (the mean where only one) and the per-checkpoint values."""

    label: str
    level: str
    unit: str
    mean: float
    low: float
    high: float
    values: tuple[float, ...]


def level_summaries(errors: Mapping[str, Sequence[LevelErrors]]) -> list[LevelSummary]:
    """Per label and level, the mean over the label's checkpoints with a 95% t-interval (the
    report's :func:`~globaldiff.report.summarize`, as the ablation table's cells)."""
    from ..report import summarize

    summaries = []
    for label, runs in errors.items():
        for field, name, unit in LEVELS:
            stats = summarize([run.level(field) for run in runs])
            low, high = stats.interval if stats.n > 1 else (stats.mean, stats.mean)
            summaries.append(LevelSummary(label, name, unit, stats.mean, low, high, stats.values))
    return summaries


def write_levels_csv(summaries: Sequence[LevelSummary], path: str | Path) -> Path:
    """``label, level, unit, mean, ci_low, ci_high, checkpoints, values`` (the per-checkpoint
    values joined by ``;``), one line per label and level; written atomically."""
    path = Path(path)
    with atomic_output(path) as tmp, tmp.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            ("label", "level", "unit", "mean", "ci_low", "ci_high", "checkpoints", "values")
        )
        for s in summaries:
            writer.writerow(
                (s.label, s.level, s.unit, f"{s.mean:.6g}", f"{s.low:.6g}", f"{s.high:.6g}",
                 len(s.values), ";".join(f"{v:.6g}" for v in s.values))
            )  # fmt: skip
    return path


@dataclass(frozen=True)
class LevelStep:
    """One level's change from the label above (:func:`level_steps`): ``delta`` = the label's
    mean minus the previous label's, ``(low, high)`` the 95% Welch interval of ``delta``, ``p``
    Welch's two-sided p and ``p_holm`` that p Holm-adjusted over every step and level (the
    interval and both p are ``None`` where either label has one checkpoint)."""

    label: str
    previous: str
    level: str
    unit: str
    delta: float
    low: float | None
    high: float | None
    p: float | None
    p_holm: float | None


def level_steps(summaries: Sequence[LevelSummary]) -> list[LevelStep]:
    """Each label against the label above it, in the order the labels were given (the held seed
    left out), at every level: the ablation report's step statistics
    (:func:`~globaldiff.report.difference`: Welch's interval and p over the checkpoints' values)
    and its Holm adjustment over all the steps and levels together
    (:func:`~globaldiff.report.holm_adjust`), so that a term's effect at its own level reads as
    the table's steps do."""
    from ..report import difference, holm_adjust, summarize

    labels = list(dict.fromkeys(s.label for s in summaries if s.label != HELD_SEED))
    by_key = {(s.label, s.level): s for s in summaries}
    steps = []
    for previous, label in pairwise(labels):
        for _, name, unit in LEVELS:
            diff = difference(
                summarize(list(by_key[label, name].values)),
                summarize(list(by_key[previous, name].values)),
            )
            steps.append(
                LevelStep(label, previous, name, unit, diff.delta, diff.lo, diff.hi,
                          diff.p_value, None)
            )  # fmt: skip
    tested = [i for i, step in enumerate(steps) if step.p is not None]
    for i, p_holm in zip(tested, holm_adjust([steps[i].p for i in tested]), strict=True):
        steps[i] = replace(steps[i], p_holm=p_holm)
    return steps


def write_level_steps_csv(steps: Sequence[LevelStep], path: str | Path) -> Path:
    """``label, previous, level, unit, delta, ci_low, ci_high, p, p_holm`` (empty where
    undefined), one line per step and level; written atomically."""
    path = Path(path)

    def number(value: float | None) -> str:
        return "" if value is None else f"{value:.6g}"

    with atomic_output(path) as tmp, tmp.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            ("label", "previous", "level", "unit", "delta", "ci_low", "ci_high", "p", "p_holm")
        )
        for step in steps:
            writer.writerow(
                (step.label, step.previous, step.level, step.unit,
                 *map(number, (step.delta, step.low, step.high, step.p, step.p_holm)))
            )  # fmt: skip
    return path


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
