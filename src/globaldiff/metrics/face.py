"""Face errors, MSE and LVD (lip/landmark vertex velocity difference), as a torchmetrics ``Metric``.

Followed: PantoMatrix ``emage_evaltools/mertic.py`` classes ``MSEFace`` and ``LVDFace``. For one
sequence, with ``p``, ``g`` the predicted and true frames flattened to ``(T, C)``:

    MSE: sum_{t,c} (p - g)^2                                  / (T * C)
    LVD: sum_{t=1}^{T-1} sum_c |(p_t - p_{t-1}) - (g_t - g_{t-1})|  / (T * C)

summed over sequences in both numerator and denominator (so longer sequences weigh more). LVD is
the L1 difference of the predicted and true frame-to-frame velocities (per frame, not per
second). Its denominator is ``T * C`` although there are ``(T - 1) * C`` differences: that is
``emage_evaltools``' definition (``counter += t * c``), kept so the numbers match; it is
``(T-1)/T`` times the plain mean. (EMAGE's older training loop, ``scripts/EMAGE_2024``, used
``L1(p[1:] - g[:-1], g[1:] - g[:-1])``, a different quantity; not followed.)

Inputs: the 100 FLAME expression coefficients ``(T, 100)`` by default, or vertices ``(T, V, 3)``
(any ``(T, ...)`` is flattened per frame). **Scale**: the EMAGE/BEAT2 tables compute both on the
face *vertices* (metres) of SMPL-X driven by jaw pose + expressions only (body, root and
translation zeroed) and print MSE x10^7 (header "x10^-7") and LVD x10^5 ("x10^-5"). Values on
coefficients are raw and not comparable to those tables.

For its interval over 10 s blocks the metric keeps, per 10 s block, the block's squared and velocity
errors (a frame-to-frame difference belongs to the block of its later frame) and its element
count; the blocks sum exactly to the values above.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric

from .intervals import BLOCK_SECONDS, BlockSumMetric, IntervalConfig, ratio

__all__ = ["FaceErrors"]


class FaceErrors(BlockSumMetric, Metric):
    """Face MSE and LVD over sequences (``emage_evaltools`` ``MSEFace`` / ``LVDFace``), raw.

    ``update(pred, target)``: ONE sequence, ``(T, 100)`` expression coefficients (or ``(T, V, 3)``
    vertices; anything ``(T, ...)``, flattened per frame), same shape for both.
    ``compute()``: ``{"face_mse": sum (p-g)^2 / sum T*C, "face_lvd": sum |dp - dg| / sum T*C}``,
    float64 scalars (NaN before any update); ``d`` is the frame-to-frame difference. See the
    module docstring for the denominator and the scale of the EMAGE tables.
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    squared_error_sum: Tensor
    velocity_error_sum: Tensor
    num_elements: Tensor

    def __init__(self, fps: float = 30.0, block_seconds: float = BLOCK_SECONDS, **kwargs) -> None:
        super().__init__(**kwargs)
        for name in ("squared_error_sum", "velocity_error_sum", "num_elements"):
            self.add_state(name, torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self._init_blocks(3, fps, block_seconds)

    def update(self, pred: Tensor, target: Tensor, key: int | None = None) -> None:
        """Add ONE sequence: ``pred`` and ``target`` ``(T, ...)`` of the same shape; ``key`` names
        it for the intervals."""
        if pred.shape != target.shape:
            raise ValueError(
                f"pred and target shapes differ: {tuple(pred.shape)} vs {tuple(target.shape)}"
            )
        if pred.ndim < 2:
            raise ValueError(f"expected (T, C) or (T, V, 3), got {tuple(pred.shape)}")
        device = self.num_elements.device
        p = pred.detach().to(device=device, dtype=torch.float64).reshape(pred.shape[0], -1)
        g = target.detach().to(device=device, dtype=torch.float64).reshape(target.shape[0], -1)
        key = self._sequence_key(key)
        squared = (p - g).square().sum(dim=1)
        velocity = (p.diff(dim=0) - g.diff(dim=0)).abs().sum(dim=1)
        self.squared_error_sum = self.squared_error_sum + squared.sum()
        self.velocity_error_sum = self.velocity_error_sum + velocity.sum()
        self.num_elements = self.num_elements + p.numel()
        frames = len(p)
        sums = np.zeros((self.layout.count(frames), 3))
        np.add.at(sums[:, 0], self.layout.of(np.arange(frames), frames), squared.cpu().numpy())
        np.add.at(sums[:, 1], self.layout.of(np.arange(1, frames), frames), velocity.cpu().numpy())
        np.add.at(sums[:, 2], self.layout.of(np.arange(frames), frames), float(p.shape[1]))
        self._add_blocks(key, sums)

    def compute(self) -> dict[str, Tensor]:
        """``{"face_mse": ..., "face_lvd": ...}`` (float64 scalars)."""
        if self.num_elements <= 0:
            nan = torch.full((), float("nan"), dtype=torch.float64, device=self.num_elements.device)
            return {"face_mse": nan, "face_lvd": nan.clone()}
        return {
            "face_mse": self.squared_error_sum / self.num_elements,
            "face_lvd": self.velocity_error_sum / self.num_elements,
        }

    def intervals(self, config: IntervalConfig | None = None) -> dict[str, tuple | None]:
        """``{"face_mse": (lo, hi), "face_lvd": (lo, hi)}`` block intervals."""
        return {
            name: self.interval(config, lambda s, c=column: ratio(s[:, c], s[:, 2]))
            for column, name in ((0, "face_mse"), (1, "face_lvd"))
        }
