"""Beat alignment (BC, "BeatAlign") as a torchmetrics ``Metric``, as the BEAT2 literature computes it.

Followed: PantoMatrix ``emage_evaltools/mertic.py`` class ``BC`` at commit 0bbb03d, fed the way
``train_emage_audio.py``'s ``evaluation_fn`` feeds it; that is the protocol of the EMAGE/BEAT2
tables. ``protocol="beat2"`` (the default) reproduces it exactly, including its threshold-index
behaviour; ``protocol="strict"`` differs in that one place (see below and ``docs/metrics.md``).

1. **Audio beats** = onsets: ``librosa.onset.onset_detect(y, sr=16000, hop_length=512,
   units="time")`` on the 16 kHz waveform *cut* to samples ``[2 * 16000, int((T - 60) / 30 *
   16000))`` (``t_start=2*16000``, ``t_end=int((t-60)/30*16000)``). At 16 kHz librosa's default
   peak-picking windows (``0.03 s // hop``) round to 0 frames, so one transient often gives
   onsets on two adjacent frames (32 ms apart); kept, as in ``emage_evaltools``.
2. **Motion beats**: joint speed by central differences (forward/backward at the two ends) over
   the *whole* sequence, in m/s, divided per joint by the BEAT2 mean joint speed
   ``mean_vel_smplxflame_30.npy`` (``mmae``); the local minima of that normalised speed found by
   ``scipy.signal.argrelextrema(v[t_start:t_end], np.less, order=7)`` on the frames ``[60,
   T - 60)``, kept only where the normalised speed is above ``threshold = 0.10``.
   **The threshold index.** ``argrelextrema`` returns indices relative to the window, and
   ``emage_evaltools`` tests them against the mask of the *whole* sequence
   (``j in np.where(vel[:, i] > threshold)``): a minimum at frame ``60 + j`` is kept when the
   speed at frame ``j``, 2 s earlier, is above the threshold. Every published BEAT2 table carries
   that behaviour, so ``protocol="beat2"`` does the same. ``protocol="strict"`` tests the speed at
   the minimum's own frame ``60 + j``. The two agree when nothing is trimmed.
3. **Score**: for each upper-body joint (3, 6, 9, 12-21), the mean over onsets ``b`` of
   ``exp(-d_b^2 / (2 sigma^2))`` with ``d_b`` the distance (s) from ``b`` to the nearest beat of
   that joint (``GAHR``, ``sigma = 0.3``); a joint with no beats scores 0; the sequence score is
   the mean over the 13 joints.
4. **Aggregate**: sequences weighted by their evaluated length ``T - 120`` frames
   (``compute(..., length=t-120)``), i.e. ``sum(score * (T - 2*trim)) / sum(T - 2*trim)``.

Range [0, 1], higher is better; **raw** value. EMAGE/BEAT2 tables print BC x10 (header
"BC x10^-1"): EMAGE's printed 7.724 is a raw 0.7724.

Positions: ``emage_evaltools`` computes them with SMPL-X at zero translation *and zero global
orientation* (body-relative). The evaluation (:mod:`globaldiff.evaluation`) passes positions
computed that way (:meth:`~globaldiff.representation.MotionRepresentation.body_positions`); a
turning body's speeds differ otherwise.

Conventions of this implementation, where ``emage_evaltools`` has none:

- ``mean_speed`` is the per-joint normaliser (BEAT2's file, or a training split's mean speeds).
  ``None`` means speeds in m/s, for unit tests; the evaluation never passes ``None`` (it resolves
  ``metrics.mean_speed`` or stops with an error). ``emage_evaltools`` without the file warns and
  divides by the first sequence's maximum speed, for all later sequences too.
- Onsets given directly (``onsets=``) are in seconds from the sequence start and are kept in
  ``[trim, T/fps - trim)``; detected onsets are shifted back to sequence time. Distances do not
  depend on that shift.
- A sequence with no onsets after trimming (or ``T <= 2 * trim`` frames) contributes nothing, to
  score or weight (``emage_evaltools`` would divide by zero).
- Per 10 s block the metric also keeps the sufficient statistics of its estimate, for the block
  intervals (:mod:`globaldiff.metrics.intervals`): each onset's joint-averaged score, weighted by
  its sequence's ``(T - 2 trim) / onsets``, so the blocks sum exactly to the value above.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from scipy.signal import argrelextrema
from torch import Tensor
from torchmetrics import Metric

from globaldiff.kinematics import SMPLX_JOINT_GROUPS
from globaldiff.utils.librosa_import import import_librosa

from .intervals import BLOCK_SECONDS, BlockSumMetric, ratio

__all__ = [
    "BEAT_ALIGN_THRESHOLD",
    "PROTOCOLS",
    "BeatAlign",
    "beat_align_score",
    "check_protocol",
    "detect_onsets",
    "joint_speed",
    "motion_beats",
]

# emage_evaltools ``BC.threshold``: a motion beat's normalised speed must exceed it.
BEAT_ALIGN_THRESHOLD = 0.10
# "beat2": emage_evaltools exactly (the published tables); "strict": the threshold tested at the
# beat's own frame. The one switch, ``metrics.protocol`` in the configs.
PROTOCOLS = ("beat2", "strict")

_UPPER_BODY: tuple[int, ...] = SMPLX_JOINT_GROUPS["upper_body"]


def check_protocol(protocol: str) -> str:
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown metrics protocol {protocol!r}: choose one of {list(PROTOCOLS)}")
    return protocol


def _as_numpy(x: Tensor | np.ndarray | Sequence[float], dtype=np.float64) -> np.ndarray:
    if isinstance(x, Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=dtype)


def joint_speed(positions: Tensor | np.ndarray, fps: float = 30.0) -> np.ndarray:
    """Per-joint speed ``(T, J)`` in units/s of positions ``(T, J, 3)`` sampled at ``fps``.

    Central differences ``(x[t+1] - x[t-1]) * fps / 2`` inside, forward and backward differences at
    the two ends (``np.gradient``, as ``emage_evaltools``). ``T >= 2``.
    """
    pos = _as_numpy(positions)
    if pos.ndim != 3 or pos.shape[-1] != 3:
        raise ValueError(f"positions must have shape (T, J, 3), got {pos.shape}")
    if pos.shape[0] < 2:
        raise ValueError(f"need at least 2 frames for a speed, got {pos.shape[0]}")
    vel = np.gradient(pos, 1.0 / fps, axis=0, edge_order=1)
    return np.linalg.norm(vel, axis=-1)


def motion_beats(
    positions: Tensor | np.ndarray,
    fps: float = 30.0,
    *,
    mean_speed: Tensor | np.ndarray | None = None,
    order: int = 7,
    threshold: float = BEAT_ALIGN_THRESHOLD,
    joints: Sequence[int] = _UPPER_BODY,
    start: int = 0,
    end: int | None = None,
    protocol: str = "beat2",
) -> list[np.ndarray]:
    """Motion beats of one sequence: for each joint in ``joints``, the beat times in seconds.

    ``v = speed / mean_speed`` over the whole sequence (:func:`joint_speed`; no division when
    ``mean_speed`` is None); the candidates of joint ``j`` are the local minima
    ``i = argrelextrema(v[start:end, j], np.less, order=order)`` (window-relative), at frames
    ``start + i``. ``protocol="beat2"`` keeps those with ``v[i, j] > threshold`` (the whole
    sequence's speed at the window-relative index, as ``emage_evaltools``), ``"strict"`` those
    with ``v[start + i, j] > threshold``. Times are ``(start + i) / fps``, from the sequence start.
    """
    check_protocol(protocol)
    speed = joint_speed(positions, fps)
    if mean_speed is not None:
        norm = _as_numpy(mean_speed).reshape(-1)
        if norm.shape[0] != speed.shape[1]:
            raise ValueError(
                f"mean_speed has {norm.shape[0]} joints, positions have {speed.shape[1]}"
            )
        speed = speed / norm
    total = speed.shape[0]
    end = total if end is None else min(int(end), total)
    start = max(int(start), 0)
    offset = 0 if protocol == "beat2" else start
    beats: list[np.ndarray] = []
    for j in joints:
        if end - start < 1:
            beats.append(np.zeros(0))
            continue
        (idx,) = argrelextrema(speed[start:end, j], np.less, order=order)
        idx = idx[speed[idx + offset, j] > threshold] + start
        beats.append(idx.astype(np.float64) / fps)
    return beats


def _onset_scores(onsets: np.ndarray, per_joint: Sequence[np.ndarray], sigma: float) -> np.ndarray:
    """Per onset ``(N,)``: the mean over joints of ``exp(-d^2 / (2 sigma^2))`` (0 for a joint
    without beats), ``d`` the distance to the joint's nearest beat."""
    scores = np.zeros((len(per_joint), onsets.size))
    for row, beats in enumerate(per_joint):
        if beats.size:
            dist = np.abs(onsets[:, None] - beats[None, :]).min(axis=1)
            scores[row] = np.exp(-(dist**2) / (2.0 * sigma**2))
    return scores.mean(axis=0)


def beat_align_score(
    onsets_s: Tensor | np.ndarray | Sequence[float],
    beats_s: Tensor | np.ndarray | Sequence[float] | Sequence[np.ndarray],
    sigma: float = 0.3,
) -> float:
    """BC of one sequence: mean over joints of the mean over onsets of ``exp(-d^2 / (2 sigma^2))``.

    ``d`` is the distance (s) from an onset to the nearest motion beat of the joint
    (``emage_evaltools`` ``BC.GAHR`` with ``a`` = motion beats, ``b`` = onsets). ``beats_s`` is one
    1-D array of beat times (one joint) or a sequence of them (one per joint, as
    :func:`motion_beats` returns); a joint with no beats scores 0. NaN when there is no onset.
    """
    onsets = _as_numpy(onsets_s).reshape(-1)
    if isinstance(beats_s, (Tensor, np.ndarray)) or all(np.ndim(b) == 0 for b in beats_s):
        per_joint = [_as_numpy(beats_s).reshape(-1)]
    else:
        per_joint = [_as_numpy(b).reshape(-1) for b in beats_s]
    if onsets.size == 0:
        return float("nan")
    if not per_joint:
        raise ValueError("beats_s has no joint")
    return float(_onset_scores(onsets, per_joint, sigma).mean())


def detect_onsets(
    audio: Tensor | np.ndarray,
    sample_rate: int = 16000,
    hop_length: int = 512,
    start_s: float = 0.0,
    end_s: float | None = None,
) -> np.ndarray:
    """Audio onsets (s, from the waveform start) detected on ``audio[start_s:end_s]``.

    ``librosa.onset.onset_detect(y, sr=sample_rate, hop_length=hop_length, units="time")`` on the
    cut mono waveform (as ``emage_evaltools`` ``BC.load_audio``: samples ``[round(start_s * sr),
    int(end_s * sr))``), shifted by ``start_s``.
    """
    librosa = import_librosa()  # slow first import (numba): kept out of module import

    y = _as_numpy(audio, dtype=np.float32).reshape(-1)
    a0 = round(start_s * sample_rate)
    a1 = y.shape[0] if end_s is None else int(end_s * sample_rate)
    short = np.ascontiguousarray(y[a0:a1])
    if short.size == 0:
        return np.zeros(0)
    onsets = librosa.onset.onset_detect(
        y=short, sr=sample_rate, hop_length=hop_length, units="time"
    )
    return np.asarray(onsets, dtype=np.float64) + a0 / sample_rate


class BeatAlign(BlockSumMetric, Metric):
    """Beat alignment (BC) of motion to speech, length-weighted over sequences (EMAGE protocol).

    Per sequence (``update``): the first and last ``trim_seconds`` are ignored (frames
    ``[trim, T - trim)`` with ``trim = round(trim_seconds * fps)``, for onsets and motion beats
    alike); score = mean over ``joints`` of the mean over onsets of
    ``exp(-d^2 / (2 sigma^2))``, ``d`` the distance (s) to the joint's nearest motion beat
    (:func:`motion_beats`, :func:`beat_align_score`). ``compute()`` =
    ``sum(score_i * n_i) / sum(n_i)`` with ``n_i = T_i - 2 trim`` the evaluated frames (EMAGE's
    ``length=t-120``). Raw value in [0, 1]; EMAGE/BEAT2 tables print it x10. See the module
    docstring for the constants, the protocols and the conventions.

    Args:
        fps: motion frame rate.
        sample_rate, hop_length: of the waveform and of librosa's onset detection.
        sigma: the Gaussian width (s), 0.3 for BEAT/BEAT2 (0.5 for TalkShow, per PantoMatrix).
        order: ``argrelextrema`` neighbourhood (frames each side), 7.
        threshold: minimum normalised speed of a motion beat, 0.10 (``emage_evaltools``).
        trim_seconds: ignored at each end, 2.0.
        joints: joints scored, the 13 upper-body joints by default.
        mean_speed: per-joint speed normaliser ``(J,)`` (BEAT2's
            ``mean_vel_smplxflame_30.npy``); None = speeds in m/s.
        protocol: ``"beat2"`` (``emage_evaltools`` exactly) or ``"strict"`` (the threshold at the
            beat's own frame).
        block_seconds: the resampling block length (:meth:`interval`).

    ``update(positions, audio=None, onsets=None, key=None)``: ONE sequence, positions
    ``(T, J, 3)`` (metres) at ``fps`` and either the waveform at ``sample_rate`` (onsets detected)
    or onset times (s, from the sequence start); ``key`` identifies the sequence for the
    intervals. A sequence with no onset after trimming contributes nothing.
    ``compute()``: float64 scalar; NaN before any sequence contributed.
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    score_sum: Tensor
    frame_sum: Tensor

    def __init__(
        self,
        fps: float = 30.0,
        sample_rate: int = 16000,
        hop_length: int = 512,
        sigma: float = 0.3,
        order: int = 7,
        threshold: float = BEAT_ALIGN_THRESHOLD,
        trim_seconds: float = 2.0,
        joints: Sequence[int] = _UPPER_BODY,
        mean_speed: Tensor | np.ndarray | None = None,
        protocol: str = "beat2",
        block_seconds: float = BLOCK_SECONDS,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        if fps <= 0 or sample_rate <= 0 or hop_length <= 0:
            raise ValueError("fps, sample_rate and hop_length must be positive")
        if sigma <= 0:
            raise ValueError(f"sigma must be positive, got {sigma}")
        if order < 1:
            raise ValueError(f"order must be >= 1, got {order}")
        if trim_seconds < 0:
            raise ValueError(f"trim_seconds must be >= 0, got {trim_seconds}")
        self.fps = float(fps)
        self.sample_rate = int(sample_rate)
        self.hop_length = int(hop_length)
        self.sigma = float(sigma)
        self.order = int(order)
        self.threshold = float(threshold)
        self.trim_seconds = float(trim_seconds)
        self.protocol = check_protocol(protocol)
        self.joints = tuple(int(j) for j in joints)
        if not self.joints:
            raise ValueError("joints is empty")
        self.mean_speed = None if mean_speed is None else _as_numpy(mean_speed).reshape(-1)
        self.add_state("score_sum", torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("frame_sum", torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self._init_blocks(2, fps, block_seconds)

    @property
    def trim_frames(self) -> int:
        return round(self.trim_seconds * self.fps)

    def onset_window(self, num_frames: int) -> tuple[float, float]:
        """The evaluated time window (s) of a ``num_frames`` sequence, where onsets are detected."""
        return self.trim_frames / self.fps, (num_frames - self.trim_frames) / self.fps

    def detect_onsets(self, audio: Tensor | np.ndarray, num_frames: int) -> np.ndarray:
        """Onsets (s, sequence time) of a ``num_frames`` sequence's waveform, as ``update`` finds them."""
        return detect_onsets(
            audio, self.sample_rate, self.hop_length, *self.onset_window(num_frames)
        )

    def _sequence(
        self,
        positions: Tensor | np.ndarray,
        audio: Tensor | np.ndarray | None,
        onsets: Tensor | np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """(kept onsets (N,), their joint-averaged scores (N,), evaluated frames) of one sequence."""
        if (audio is None) == (onsets is None):
            raise ValueError("pass exactly one of audio= and onsets=")
        pos = _as_numpy(positions)
        if pos.ndim != 3 or pos.shape[-1] != 3:
            raise ValueError(f"positions must have shape (T, J, 3), got {pos.shape}")
        total = pos.shape[0]
        start, end = self.trim_frames, total - self.trim_frames
        empty = np.zeros(0)
        if end - start < 1 or total < 2:
            return empty, empty, 0
        t0, t1 = self.onset_window(total)
        found = self.detect_onsets(audio, total) if audio is not None else _as_numpy(onsets)
        found = found.reshape(-1)
        found = found[(found >= t0) & (found < t1)]
        if found.size == 0:
            return empty, empty, 0
        beats = motion_beats(
            pos, self.fps, mean_speed=self.mean_speed, order=self.order,
            threshold=self.threshold, joints=self.joints, start=start, end=end,
            protocol=self.protocol,
        )  # fmt: skip
        return found, _onset_scores(found, beats, self.sigma), end - start

    def sequence_score(
        self,
        positions: Tensor | np.ndarray,
        audio: Tensor | np.ndarray | None = None,
        onsets: Tensor | np.ndarray | None = None,
    ) -> tuple[float, int]:
        """(score, evaluated frames) of one sequence, without touching the state.

        The score is NaN and the frames 0 when the sequence contributes nothing.
        """
        _, scores, frames = self._sequence(positions, audio, onsets)
        return (float(scores.mean()), frames) if frames else (float("nan"), 0)

    def update(
        self,
        positions: Tensor,
        audio: Tensor | np.ndarray | None = None,
        onsets: Tensor | np.ndarray | None = None,
        key: int | None = None,
    ) -> None:
        """Score ONE sequence ``(T, J, 3)`` against its waveform or its onset times (s)."""
        key = self._sequence_key(key)
        found, scores, frames = self._sequence(positions, audio, onsets)
        total = int(np.shape(positions)[0])
        sums = np.zeros((self.layout.count(total), 2))
        if frames:
            score = float(scores.mean())
            self.score_sum = self.score_sum + score * frames
            self.frame_sum = self.frame_sum + frames
            # Each onset carries its share of the sequence's weight, so the blocks sum to it.
            block = self.layout.of(np.floor(found * self.fps), total)
            share = frames / found.size
            np.add.at(sums[:, 0], block, share * scores)
            np.add.at(sums[:, 1], block, share)
        self._add_blocks(key, sums)

    def compute(self) -> Tensor:
        """Length-weighted mean BC (float64 scalar; NaN when nothing contributed)."""
        if self.frame_sum <= 0:
            return torch.full((), float("nan"), dtype=torch.float64, device=self.frame_sum.device)
        return self.score_sum / self.frame_sum

    def _value(self, sums: np.ndarray) -> np.ndarray:
        return ratio(sums[:, 0], sums[:, 1])
