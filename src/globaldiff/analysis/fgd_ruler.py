"""The FGD ruler's self-check: how far known perturbations of the ground truth land from it.

A ruler that is to separate models must, on the same split and evaluator, put

- ground truth against itself (its two halves, other recordings' clips, the same motion shifted in
  time) near its floor,
- rotation noise of growing size monotonically further away, and
- the still mean pose far away.

:func:`fgd_ruler` measures FGD (with its interval over 10 s blocks) for each probe against the
split's ground truth; ``globaldiff-analyze fgd-ruler`` writes the table as CSV and a PNG. The noise
probes add i.i.d. Gaussian noise to the 6D entries of every joint's rotation, per frame, and
re-orthonormalise (Gram-Schmidt), once on the *local* rotations and once on the *global* ones:
local noise is what a local-rotation model's errors look like, global noise what a
global-rotation model's look like after the evaluator's conversion to local rotations.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..kinematics import matrix_to_rot6d, rot6d_to_matrix
from ..metrics import FrechetGestureDistance, IntervalConfig
from ..representation import MotionRepresentation
from ..utils.io import atomic_output

__all__ = ["NOISE_SIGMAS", "RulerProbe", "fgd_ruler", "plot_ruler", "write_ruler_csv"]

NOISE_SIGMAS = (0.01, 0.03, 0.1)


@dataclass(frozen=True)
class RulerProbe:
    """One line of the self-check: FGD of ``probe`` against the ground truth."""

    probe: str
    group: str  # "floor", "noise_local", "noise_global" or "far"
    fgd: float
    fgd_lo: float | None
    fgd_hi: float | None
    rows: int


def _noisy(
    frames: torch.Tensor,
    representation: MotionRepresentation,
    sigma: float,
    space: str,
    generator: torch.Generator,
) -> tuple[torch.Tensor, MotionRepresentation]:
    """Frames with 6D noise of ``sigma`` on the local or global rotations, as valid rotations."""
    target = MotionRepresentation(space)
    rotations = (
        representation.local_rotations(frames)
        if space == "local"
        else representation.global_rotations(frames)
    )
    rot6d = matrix_to_rot6d(rotations)
    noise = torch.randn(rot6d.shape, generator=generator, dtype=rot6d.dtype) * sigma
    noisy = rot6d_to_matrix(rot6d + noise)
    translation = representation.split(frames)[1]
    return torch.cat((matrix_to_rot6d(noisy).flatten(-2), translation), dim=-1), target


def fgd_ruler(
    evaluator,
    recordings: Sequence[dict[str, Any]],
    representation: MotionRepresentation,
    mean_pose: torch.Tensor | None = None,
    other_split: Sequence[dict[str, Any]] | None = None,
    sigmas: Sequence[float] = NOISE_SIGMAS,
    seed: int = 0,
    interval: IntervalConfig | None = None,
    block_seconds: float = 10.0,
) -> list[RulerProbe]:
    """FGD against the ground truth of ``recordings`` (a split) for every probe.

    ``evaluator`` is an :class:`~globaldiff.lightning.evaluator_module.EvaluatorModule`;
    ``mean_pose`` the training mean frame ``(333,)`` (the probe is skipped without it). Probes:

    - ``other split``: the ground truth of ``other_split`` (other recordings of the same
      speakers): an independent sample of real motion, the floor a perfect generator would reach;
    - ``halves``: the first against the second half of each recording (half the rows each);
    - ``other recording``: each recording against the next one's motion (tiled or cut to its
      length); as sets these are nearly the same rows, so it tests little but the pairing;
    - ``time shift``: each recording rolled by half its length;
    - ``noise local/global sigma`` and ``mean pose``.

    The noise, shift and other-recording probes are paired with the ground truth frame by frame
    (the same motion, perturbed), so they sit below the unpaired floors when the perturbation is
    small: compare them with each other, and the unpaired ones with ``other split``.
    """
    from ..evaluation import random_clip

    generator = torch.Generator().manual_seed(seed)
    metrics: dict[str, tuple[str, FrechetGestureDistance]] = {}

    def metric(name: str, group: str) -> FrechetGestureDistance:
        if name not in metrics:
            made = FrechetGestureDistance(evaluator.feature_dim, block_seconds=block_seconds)
            metrics[name] = (group, made)
        return metrics[name][1]

    step = evaluator.row_frames

    def rows_of(frames: torch.Tensor, frames_rep: MotionRepresentation):
        features = evaluator.sequence_features(frames, frames_rep)
        return features, np.arange(len(features)) * step

    def pair(name: str, group: str, key: int, real, fake, total: int, part=slice(None)) -> None:
        """Add a recording's true rows (or a part) against ``fake`` rows to the probe ``name``."""
        m = metric(name, group)
        (x, starts), (y, fake_starts) = real, fake
        m.update(x[part], True, key=key, frames=starts[part], num_frames=total)
        m.update(y, False, key=key, frames=fake_starts, num_frames=total)

    for key, recording in enumerate(recordings):
        truth = recording["motion"].float()
        total = len(truth)
        real = rows_of(truth, representation)
        half = len(real[0]) // 2
        second_half = (real[0][half:], real[1][half:])
        pair("halves", "floor", key, real, second_half, total, part=slice(None, half))
        if len(recordings) > 1:
            clip = random_clip(recordings, key, total).float()
            pair("other recording", "floor", key, real, rows_of(clip, representation), total)
        shifted = torch.roll(truth, shifts=total // 2, dims=0)
        pair("time shift", "floor", key, real, rows_of(shifted, representation), total)
        for space in ("local", "global"):
            for sigma in sigmas:
                noisy = rows_of(*_noisy(truth, representation, sigma, space, generator))
                pair(f"noise {space} {sigma:g}", f"noise_{space}", key, real, noisy, total)
        if mean_pose is not None:
            still = rows_of(mean_pose.float().expand(total, -1), representation)
            pair("mean pose", "far", key, real, still, total)
    if other_split:
        m = metric("other split", "floor")
        for key, recording in enumerate(recordings):
            rows, starts = rows_of(recording["motion"].float(), representation)
            m.update(rows, True, key=key, frames=starts, num_frames=len(recording["motion"]))
        for key, recording in enumerate(other_split, start=len(recordings)):
            rows, starts = rows_of(recording["motion"].float(), representation)
            m.update(rows, False, key=key, frames=starts, num_frames=len(recording["motion"]))
    order = ["other split", "halves", "other recording", "time shift"]
    names = sorted(metrics, key=lambda n: (order.index(n) if n in order else len(order), 0))
    probes = []
    for name in names:
        group, m = metrics[name]
        ci = m.interval(interval)
        probes.append(
            RulerProbe(
                probe=name,
                group=group,
                fgd=float(m.compute()),
                fgd_lo=None if ci is None else ci[0],
                fgd_hi=None if ci is None else ci[1],
                rows=m.row_count()["fake"],
            )
        )
    return probes


def write_ruler_csv(probes: Sequence[RulerProbe], path: str | Path) -> Path:
    path = Path(path)
    with atomic_output(path) as tmp, open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(asdict(probes[0])))
        writer.writeheader()
        for probe in probes:
            writer.writerow(asdict(probe))
    return path


def plot_ruler(probes: Sequence[RulerProbe], path: str | Path, title: str = "") -> Path:
    """A horizontal bar chart of FGD per probe (log scale) with the intervals as error bars."""
    from matplotlib.figure import Figure

    colors = {"floor": "#4c72b0", "noise_local": "#dd8452", "noise_global": "#c44e52",
              "far": "#55a868"}  # fmt: skip
    figure = Figure(figsize=(8, 0.45 * len(probes) + 1.5), layout="constrained")
    axes = figure.add_subplot()
    y = np.arange(len(probes))[::-1]
    values = np.array([max(p.fgd, 1e-12) for p in probes])
    low = np.array([values[i] - max(p.fgd_lo or p.fgd, 1e-12) for i, p in enumerate(probes)])
    high = np.array([(p.fgd_hi or p.fgd) - values[i] for i, p in enumerate(probes)])
    axes.barh(y, values, xerr=[np.maximum(low, 0), np.maximum(high, 0)],
              color=[colors.get(p.group, "grey") for p in probes], capsize=3)  # fmt: skip
    axes.set_yticks(y, [f"{p.probe} ({p.rows} rows)" for p in probes])
    axes.set_xscale("log")
    axes.set_xlabel("FGD against the ground truth (log scale; bars: 95% interval)")
    axes.set_title(title or "FGD ruler self-check")
    for yi, value, up in zip(y, values, high, strict=True):
        # Beyond the whisker, so the figure and the error bar do not overlap.
        axes.annotate(f"{value:.3g}", (value + max(up, 0), yi), xytext=(6, 0),
                      textcoords="offset points", va="center", fontsize=8)  # fmt: skip
    axes.set_xlim(right=axes.get_xlim()[1] * 8)
    path = Path(path)
    with atomic_output(path) as tmp:
        figure.savefig(tmp, dpi=120, format=path.suffix.lstrip(".") or "png")
    return path
