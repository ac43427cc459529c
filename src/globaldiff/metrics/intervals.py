"""Confidence intervals for the sequence metrics, by resampling fixed-length blocks of the recordings.

A split of a co-speech corpus holds a handful of long recordings (8 per split on the synthetic
corpus, tens on one BEAT2 speaker), so resampling whole recordings has too few units to mean
anything. The resampling unit here is a **block**: a fixed-length stretch of one recording
(``block_seconds``, 10 s by default). Joint speeds decorrelate within about two seconds (on the
real BEAT2 recording in ``../shared``, the autocorrelation of the upper-body joints' speed,
averaged over the joints, is 0.12 at 1 s and 0.02 at 2 s), so 10 s blocks are close to
independent while still holding whole gestures, many onsets (for BeatAlign) and many FGD feature
rows. A recording of ``T`` frames has ``max(1, T // block_frames)`` blocks; the
remainder joins the last block, so no block is shorter than ``block_frames`` unless the whole
recording is.

Every metric keeps, per block, the *sufficient statistics* of its estimate (sums of numerators
and denominators, or feature rows): the point estimate is exactly the metric's usual value (the
sum over all blocks), and a resample re-weights the blocks. The states are gathered across
processes and sorted by ``(sequence key, block)``, so an interval does not depend on how the
recordings were sharded over DDP ranks.

Methods (``IntervalConfig.method``):

- ``"jackknife"`` (default): the delete-one-block jackknife, ``value +- t_{B-1} * se`` with
  ``se^2 = (B - 1) / B * sum_i (value_(i) - mean)^2``. Deterministic and cheap (B evaluations).
- ``"bca"`` / ``"percentile"``: ``scipy.stats.bootstrap`` over the block indices
  (``resamples`` draws, fixed ``seed``); for the ratio metrics only.

Measured (``docs/metrics.md``, 300 simulated test sets of 24 blocks with skewed block means): for
a ratio of block sums the jackknife-t interval covered the true mean 94.7% of the time at 1.02x
the ideal width, BCa 92% and the percentile bootstrap 91%. FGD is not a ratio: a bootstrap
resample repeats blocks, and repeated feature rows bias the Fréchet distance upwards, so its
bootstrap intervals did not even contain the estimate; FGD therefore always uses the jackknife.
A degenerate statistic (the same value whatever is left out, e.g. the diversity of a still pose)
gets the point interval ``[v, v]``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

__all__ = [
    "BLOCK_SECONDS",
    "INTERVAL_METHODS",
    "BlockLayout",
    "BlockSumMetric",
    "IntervalConfig",
    "block_interval",
    "bootstrap_interval",
    "jackknife_interval",
    "ratio",
]

BLOCK_SECONDS = 10.0
INTERVAL_METHODS = ("jackknife", "bca", "percentile")


@dataclass(frozen=True)
class BlockLayout:
    """Fixed-length blocks of one sequence: the resampling units of the intervals."""

    block_seconds: float = BLOCK_SECONDS
    fps: float = 30.0

    def __post_init__(self) -> None:
        if not self.block_seconds > 0:
            raise ValueError(f"block_seconds must be positive, got {self.block_seconds}")

    @property
    def block_frames(self) -> int:
        return max(1, round(self.block_seconds * self.fps))

    def count(self, num_frames: int) -> int:
        """Blocks of a ``num_frames``-frame sequence: at least one, the remainder in the last."""
        return max(1, int(num_frames) // self.block_frames)

    def of(self, frames: np.ndarray, num_frames: int) -> np.ndarray:
        """Block index of each frame index in ``frames`` (any shape) of a ``num_frames`` sequence."""
        frames = np.asarray(frames, dtype=np.int64)
        return np.clip(frames // self.block_frames, 0, self.count(num_frames) - 1)


@dataclass(frozen=True)
class IntervalConfig:
    """How intervals are computed: ``method`` (see the module docstring), ``confidence``, and for
    the bootstrap methods ``resamples`` and the generator ``seed``."""

    method: str = "jackknife"
    confidence: float = 0.95
    resamples: int = 1000
    seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in INTERVAL_METHODS:
            raise ValueError(
                f"interval method must be one of {list(INTERVAL_METHODS)}, got {self.method!r}"
            )
        if not 0 < self.confidence < 1:
            raise ValueError(f"confidence must be in (0, 1), got {self.confidence}")
        if self.resamples < 2:
            raise ValueError("the bootstrap needs at least 2 resamples")


def _counts(indices: np.ndarray, num_blocks: int) -> np.ndarray:
    """Index draws ``(..., n)`` -> how often each block was drawn ``(..., num_blocks)``."""
    indices = np.asarray(indices, dtype=np.int64)
    lead = indices.shape[:-1]
    flat = indices.reshape(-1, indices.shape[-1])
    offsets = (np.arange(len(flat)) * num_blocks)[:, None]
    counts = np.bincount((flat + offsets).ravel(), minlength=len(flat) * num_blocks)
    return counts.reshape(*lead, num_blocks).astype(np.float64)


def jackknife_interval(
    statistic: Callable[[np.ndarray], np.ndarray], num_blocks: int, confidence: float = 0.95
) -> tuple[float, float] | None:
    """``value +- t_{B-1, (1+confidence)/2} * se`` from the ``num_blocks`` leave-one-block-out
    values of ``statistic(weights (batch, B)) -> (batch,)``; ``None`` if undefined."""
    from scipy.stats import t as student

    if num_blocks < 2:
        return None
    point = float(np.asarray(statistic(np.ones((1, num_blocks))))[0])
    if not np.isfinite(point):
        return None
    leave_out = 1.0 - np.eye(num_blocks)
    values = np.concatenate(
        [np.asarray(statistic(leave_out[i : i + 256])) for i in range(0, num_blocks, 256)]
    )
    values = values[np.isfinite(values)]
    if len(values) < 2:
        return None
    m = len(values)
    se = float(np.sqrt((m - 1) / m * np.square(values - values.mean()).sum()))
    if se <= 1e-12 * max(1.0, abs(point)):
        return point, point
    half = float(student.ppf(0.5 + confidence / 2, m - 1)) * se
    return point - half, point + half


def bootstrap_interval(
    statistic: Callable[[np.ndarray], np.ndarray], num_blocks: int, config: IntervalConfig
) -> tuple[float, float] | None:
    """``scipy.stats.bootstrap`` (``config.method``: bca or percentile) over the block indices."""
    from scipy.stats import bootstrap

    if num_blocks < 2:
        return None
    point = float(np.asarray(statistic(np.ones((1, num_blocks))))[0])
    if not np.isfinite(point):
        return None

    def on_indices(indices: np.ndarray, axis: int = -1) -> np.ndarray:
        counts = _counts(np.moveaxis(indices, axis, -1), num_blocks)
        lead = counts.shape[:-1]
        return np.asarray(statistic(counts.reshape(-1, num_blocks))).reshape(lead)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # degenerate or NaN resamples: handled below
        result = bootstrap(
            (np.arange(num_blocks),), on_indices, n_resamples=config.resamples, batch=100,
            vectorized=True, confidence_level=config.confidence,
            method="BCa" if config.method == "bca" else "percentile",
            rng=np.random.default_rng(config.seed),
        )  # fmt: skip
    lo, hi = (float(v) for v in (result.confidence_interval.low, result.confidence_interval.high))
    draws = np.asarray(result.bootstrap_distribution, dtype=np.float64)
    finite = draws[np.isfinite(draws)]
    if finite.size and np.ptp(finite) <= 1e-12 * max(1.0, abs(point)):
        return point, point
    if not (np.isfinite(lo) and np.isfinite(hi)):
        if finite.size < 2:
            return None
        alpha = (1 - config.confidence) / 2  # BCa undefined: the percentile interval
        lo, hi = (float(q) for q in np.quantile(finite, [alpha, 1 - alpha]))
    return lo, hi


def block_interval(
    statistic: Callable[[np.ndarray], np.ndarray],
    num_blocks: int,
    config: IntervalConfig | None = None,
) -> tuple[float, float] | None:
    """The ``config.confidence`` interval of a statistic of ``num_blocks`` resampling units.

    ``statistic(weights)`` maps block weights ``(batch, num_blocks)`` (how often each block is in
    a resample; all ones for the data itself) to values ``(batch,)``. Returns ``(lo, hi)``, or
    ``None`` when there are fewer than 2 blocks or the statistic is undefined on the data.
    """
    config = config or IntervalConfig()
    if config.method == "jackknife":
        return jackknife_interval(statistic, num_blocks, config.confidence)
    return bootstrap_interval(statistic, num_blocks, config)


class BlockSumMetric:
    """Mixin for a torchmetrics ``Metric`` whose value is a function of sums over blocks.

    Subclasses call :meth:`_init_blocks` in ``__init__`` (after ``Metric.__init__``), add one row
    of sums per block with :meth:`_add_blocks` in ``update``, and define :meth:`_value` (sums
    ``(batch, F)`` -> values ``(batch,)``). :meth:`interval` is then the block interval of that
    value (:func:`block_interval`), identical under DDP (the rows are gathered and sorted by sequence key and
    block). Sequence keys must be unique within one evaluation across processes: pass ``key=``
    (the recording's index) to ``update``; without it a per-process counter is used.
    """

    block_rows: list | torch.Tensor

    def _init_blocks(self, num_sums: int, fps: float, block_seconds: float) -> None:
        self.layout = BlockLayout(block_seconds, fps)
        self._num_sums = int(num_sums)
        self._next_key = 0
        self.add_state("block_rows", [], dist_reduce_fx="cat")
        # Float64 everywhere, so an empty list state on one rank gathers with the others' dtype.
        self.set_dtype(torch.float64)

    def _sequence_key(self, key: int | None) -> int:
        if key is None:
            key, self._next_key = self._next_key, self._next_key + 1
        return int(key)

    def _add_blocks(self, key: int, sums: np.ndarray) -> None:
        """One row of ``F`` sums per block of one sequence, ``sums (num_blocks, F)``."""
        sums = np.asarray(sums, dtype=np.float64).reshape(-1, self._num_sums)
        index = np.arange(len(sums), dtype=np.float64)[:, None]
        rows = np.concatenate((np.full_like(index, key), index, sums), axis=1)
        self.block_rows.append(torch.from_numpy(rows.ravel()).to(self.device))

    def block_table(self) -> np.ndarray:
        """Every block's ``(key, block, sums...)`` row ``(B, 2 + F)``, sorted (call on all ranks)."""
        with self.sync_context(should_sync=self._to_sync, should_unsync=True):
            state = self.block_rows
            if isinstance(state, list):
                state = torch.cat(state) if state else torch.zeros(0, dtype=torch.float64)
            rows = state.detach().cpu().double().numpy().reshape(-1, 2 + self._num_sums)
        return rows[np.lexsort((rows[:, 1], rows[:, 0]))]

    def _value(self, sums: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def interval(
        self,
        config: IntervalConfig | None = None,
        value: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> tuple[float, float] | None:
        """The block interval of :meth:`compute` (or of ``value(sums)``, for a metric with
        several outputs); ``None`` below 2 blocks. Call it on every rank, like ``compute``."""
        value = value or self._value
        sums = self.block_table()[:, 2:]
        return block_interval(lambda w: value(w @ sums), len(sums), config)


def ratio(numerator: np.ndarray, denominator: np.ndarray) -> np.ndarray:
    """``numerator / denominator``, NaN where the denominator is 0."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(
            denominator > 0, numerator / np.where(denominator > 0, denominator, 1), np.nan
        )
