"""L1 diversity (``L1div``, "Diversity" in the BEAT2 tables) as a torchmetrics ``Metric``.

Per sequence of joint positions ``x`` ``(T, J, 3)`` with the root at zero (``x - x[:, 0]``):

    S = sum_t sum_{j, c} |x[t, j, c] - mean_t x[., j, c]|      (sum over frames and coordinates)

and ``L1div = sum_sequences S / sum_sequences T``: the mean, per frame, of the summed absolute
deviation of all ``J * 3`` coordinates from their temporal mean within the sequence. Units:
metres (summed over the 165 coordinates of SMPL-X's 55 joints). **Raw** value, the scale the
EMAGE/BEAT2 tables print (EMAGE: 13.06).

Followed: PantoMatrix ``emage_evaltools/mertic.py`` ``L1div`` (``counter += T``,
``sum += sum(|x - mean(x, 0)|)`` over the flattened ``(T, 165)`` positions, ``avg = sum /
counter``) with the whole 55 joints, on positions from SMPL-X with zero translation *and zero
global orientation* (``get_motion_rep_numpy``), so the pelvis never moves or turns. The
evaluation passes positions computed that way (body-relative), under both protocols; joint 0 is
then constant and subtracting it changes nothing. On positions that keep the root's world
rotation (EMAGE's older training code, ``scripts/EMAGE_2024``) the numbers differ on turning
motion.

For its interval over 10 s blocks the metric also keeps, per 10 s block, the block's share of ``S`` (its
frames' deviations from the *sequence's* mean) and its frame count; the blocks sum exactly to
the value above.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric

from .intervals import BLOCK_SECONDS, BlockSumMetric, ratio

__all__ = ["L1Diversity"]


class L1Diversity(BlockSumMetric, Metric):
    """L1 diversity: ``sum_seq sum_{t,j,c} |x - mean_t x| / sum_seq T`` on root-relative positions.

    ``update(positions)``: ONE sequence ``(T, J, 3)`` (metres); joint 0 is the root and is
    subtracted per frame, then each coordinate's deviation from its mean over the sequence's frames
    is summed in absolute value over frames, joints and coordinates. ``compute()``: total / total
    frames, a float64 scalar (NaN before any update). See the module docstring for the source and
    the differences from ``emage_evaltools``.
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    total: Tensor
    frames: Tensor

    def __init__(self, fps: float = 30.0, block_seconds: float = BLOCK_SECONDS, **kwargs) -> None:
        super().__init__(**kwargs)
        self.add_state("total", torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("frames", torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self._init_blocks(2, fps, block_seconds)

    def update(self, positions: Tensor, key: int | None = None) -> None:
        """Add ONE sequence of joint positions ``(T, J, 3)``; ``key`` names it for the intervals."""
        if positions.ndim != 3 or positions.shape[-1] != 3:
            raise ValueError(f"positions must have shape (T, J, 3), got {tuple(positions.shape)}")
        key = self._sequence_key(key)
        x = positions.detach().to(device=self.total.device, dtype=torch.float64)
        if x.shape[0] == 0:
            return
        x = x - x[:, :1]
        per_frame = (x - x.mean(dim=0, keepdim=True)).abs().sum(dim=(1, 2))
        self.total = self.total + per_frame.sum()
        self.frames = self.frames + x.shape[0]
        block = self.layout.of(np.arange(len(per_frame)), len(per_frame))
        sums = np.zeros((self.layout.count(len(per_frame)), 2))
        np.add.at(sums[:, 0], block, per_frame.cpu().numpy())
        np.add.at(sums[:, 1], block, 1.0)
        self._add_blocks(key, sums)

    def compute(self) -> Tensor:
        """Total absolute deviation per frame (float64 scalar; NaN before any update)."""
        if self.frames <= 0:
            return torch.full((), float("nan"), dtype=torch.float64, device=self.total.device)
        return self.total / self.frames

    def _value(self, sums: np.ndarray) -> np.ndarray:
        return ratio(sums[:, 0], sums[:, 1])
