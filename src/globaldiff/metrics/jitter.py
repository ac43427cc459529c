"""Jitter: the mean acceleration of joints relative to the pelvis, the quantity behind the paper's
Figure 6 (the fingertip trajectories of the local and the global model).

For one sequence of joint positions ``x`` ``(T, J, 3)`` (metres, at ``fps``), relative to the
pelvis (``x - x[:, :1]``, world orientation kept, as the fingertip figure plots them):

    a_t = (x_{t+1} - 2 x_t + x_{t-1}) * fps^2        t = 1 .. T - 2
    jitter = mean over t and over the chosen joints of |a_t|      (m/s^2)

summed over sequences in numerator and denominator (longer sequences weigh more), the same
finite-difference acceleration as ``visualization.trajectory.mean_acceleration``. Over all joints
it leaves out the pelvis (joint 0, identically zero once the pelvis is subtracted); over the
fingertips it uses the ten distal finger joints (``SMPLX_FINGERTIPS``), the ends of the longest
chains, where local-rotation error accumulates most. There is no "better" direction: a model is
good when its jitter is close to the ground truth's (``gt_jitter``), too high means noise, too low
means frozen motion.

For its interval over 10 s blocks the metric keeps, per 10 s block, the summed acceleration norms (an
acceleration belongs to the block of its middle frame) and their count.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric

from ..kinematics import SMPLX_FINGERTIPS, SMPLX_NUM_JOINTS
from .intervals import BLOCK_SECONDS, BlockSumMetric, ratio

__all__ = ["ALL_JOINTS", "FINGERTIPS", "Jitter"]

ALL_JOINTS: tuple[int, ...] = tuple(range(1, SMPLX_NUM_JOINTS))
FINGERTIPS: tuple[int, ...] = tuple(SMPLX_FINGERTIPS)


class Jitter(BlockSumMetric, Metric):
    """Mean ``|d^2 x / dt^2|`` (m/s^2) of pelvis-relative joint positions over frames and joints.

    Args:
        joints: the joints averaged over (default: all but the pelvis; :data:`FINGERTIPS` for the
            fingertip jitter).
        fps: frame rate of the positions.
        block_seconds: the resampling block length (:meth:`interval`).

    ``update(positions (T, 55, 3), key=None)``: ONE sequence; ``compute()``: a float64 scalar,
    NaN before any sequence of at least 3 frames.
    """

    is_differentiable = False
    higher_is_better = None
    full_state_update = False

    norm_sum: Tensor
    count: Tensor

    def __init__(
        self,
        joints: Sequence[int] = ALL_JOINTS,
        fps: float = 30.0,
        block_seconds: float = BLOCK_SECONDS,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.joints = tuple(int(j) for j in joints)
        if not self.joints:
            raise ValueError("joints is empty")
        self.fps = float(fps)
        self.add_state("norm_sum", torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self._init_blocks(2, fps, block_seconds)

    def update(self, positions: Tensor, key: int | None = None) -> None:
        """Add ONE sequence of joint positions ``(T, J, 3)``."""
        if positions.ndim != 3 or positions.shape[-1] != 3:
            raise ValueError(f"positions must have shape (T, J, 3), got {tuple(positions.shape)}")
        key = self._sequence_key(key)
        x = positions.detach().to(device=self.norm_sum.device, dtype=torch.float64)
        frames = len(x)
        x = (x - x[:, :1])[:, list(self.joints)]
        sums = np.zeros((self.layout.count(frames), 2))
        if frames >= 3:
            acc = (x[2:] - 2 * x[1:-1] + x[:-2]) * self.fps**2
            per_frame = torch.linalg.vector_norm(acc, dim=-1).sum(dim=1)
            self.norm_sum = self.norm_sum + per_frame.sum()
            self.count = self.count + per_frame.numel() * len(self.joints)
            block = self.layout.of(np.arange(1, frames - 1), frames)
            np.add.at(sums[:, 0], block, per_frame.cpu().numpy())
            np.add.at(sums[:, 1], block, float(len(self.joints)))
        self._add_blocks(key, sums)

    def compute(self) -> Tensor:
        if self.count <= 0:
            return torch.full((), float("nan"), dtype=torch.float64, device=self.count.device)
        return self.norm_sum / self.count

    def _value(self, sums: np.ndarray) -> np.ndarray:
        return ratio(sums[:, 0], sums[:, 1])
