"""The fingertip-trajectory figure of the paper (Figure 6): one fingertip's path over 300 frames,
the local-rotation model against the global one (and the ground truth).

Error accumulation shows as jitter at the end of the chain: each panel's legend gives the mean
acceleration magnitude of the trajectory (m/s^2), the number behind what the eye sees.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..kinematics import SMPLX_JOINT_NAMES
from ..utils.io import atomic_output

__all__ = ["RIGHT_MIDDLE_FINGERTIP", "mean_acceleration", "plot_fingertip_trajectories"]

# SMPL-X has no fingertip joints; the distal middle-finger joint ends that chain (depth 10).
RIGHT_MIDDLE_FINGERTIP = SMPLX_JOINT_NAMES.index("right_middle3")


def mean_acceleration(trajectory: np.ndarray, fps: float = 30.0) -> float:
    """Mean ``|d^2 p / dt^2|`` in m/s^2 of a ``(T, 3)`` trajectory (finite differences)."""
    if len(trajectory) < 3:
        return 0.0
    acc = np.diff(np.asarray(trajectory, dtype=np.float64), n=2, axis=0) * fps**2
    return float(np.linalg.norm(acc, axis=-1).mean())


def plot_fingertip_trajectories(
    motions: Mapping[str, np.ndarray],
    out_path: str | Path | None = None,
    joint: int = RIGHT_MIDDLE_FINGERTIP,
    start: int = 0,
    frames: int = 300,
    fps: float = 30.0,
):
    """Plot joint ``joint``'s trajectory for each ``{label: positions (T, 55, 3)}`` over
    ``frames`` frames from ``start``: x, y, z against time, and the path in the front plane.

    Returns the matplotlib ``Figure``; with ``out_path`` it is also saved (atomically, format from
    the suffix). Positions are taken relative to the pelvis, so translation does not hide the hand.
    """
    from matplotlib.figure import Figure

    if not motions:
        raise ValueError("nothing to plot: give at least one motion")
    figure = Figure(figsize=(12, 6.5), layout="constrained")
    grid = figure.add_gridspec(3, 2, width_ratios=(2.2, 1))
    axes_time = [figure.add_subplot(grid[k, 0]) for k in range(3)]
    axes_path = figure.add_subplot(grid[:, 1])
    for label, positions in motions.items():
        positions = np.asarray(positions)
        if positions.ndim != 3 or positions.shape[1] <= joint:
            raise ValueError(f"{label!r}: positions must be (T, 55, 3), got {positions.shape}")
        stop = min(start + frames, len(positions))
        if stop - start < 3:
            raise ValueError(
                f"{label!r} has {len(positions)} frames; need more than start={start} + 2"
            )
        tip = positions[start:stop, joint] - positions[start:stop, 0]
        time = np.arange(start, stop) / fps
        legend = f"{label} ({mean_acceleration(tip, fps):.2f} m/s²)"
        for k, axes in enumerate(axes_time):
            axes.plot(time, tip[:, k], linewidth=1.2, label=legend if k == 0 else None)
        axes_path.plot(tip[:, 0], tip[:, 1], linewidth=1.0, label=label)
    for k, axes in enumerate(axes_time):
        axes.set_ylabel(f"{'xyz'[k]} (m)")
        axes.grid(alpha=0.3)
    axes_time[-1].set_xlabel("time (s)")
    axes_time[0].legend(loc="upper right", fontsize=8, title="mean acceleration", title_fontsize=8)
    axes_time[0].set_title(f"{SMPLX_JOINT_NAMES[joint]} relative to the pelvis")
    axes_path.set_aspect("equal", adjustable="datalim")
    axes_path.set_xlabel("x (m)")
    axes_path.set_ylabel("y (m)")
    axes_path.set_title("front view")
    axes_path.grid(alpha=0.3)
    axes_path.legend(fontsize=8)
    if out_path is not None:
        with atomic_output(out_path) as tmp:
            figure.savefig(tmp, dpi=120)
    return figure
