"""Conditional flow matching (predicting the clean sample) and streaming generation over long audio.

Path: ``x_t = (1 - (1 - sigma) t) x0 + t x1`` with ``x0 ~ N(0, I)``, ``t ~ U(0, 1)`` and
``sigma = 1e-3``. The network predicts ``x1``, and the ODE velocity follows from it::

    v(x_t, t) = (x1_hat - (1 - sigma) x_t) / (1 - (1 - sigma) t)

Samplers, all deterministic for a given generator:

- ``reinterpolate`` (default, the official GlobalDiff sampler, which its code calls "midpoint"):
  each of the ``steps`` steps predicts ``x1`` at its start and at its midpoint, and each time
  re-interpolates ``x_t`` on the straight path from the *fixed* initial noise ``x0`` to that
  prediction; the result is the last prediction itself. 2 network evaluations per step.
- ``midpoint``: a true midpoint ODE step on ``v``; its last step returns
  ``2 x1_hat(0.9) - x1_hat(0.8)``-like extrapolations, which about doubles independent prediction
  errors (measured in docs/official-recipe.md). 2 evaluations per step.
- ``euler``: one evaluation per step.

With ``seed_blend > 0`` (default 0.5, the official code) every prediction's first seed frames are
pulled towards the seed the window was given, ``x1_hat[:, :S] = (1 - w) x1_hat[:, :S] + w seed``,
before the solver uses it: the window then starts where the previous one ended.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

__all__ = ["JOINS", "FlowMatching", "overlap_windows", "savgol_smooth", "stream_windows"]

Denoiser = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (x_t, t (B,)) -> x1_hat


class FlowMatching:
    """The probability path, its training sample and the ODE samplers."""

    SOLVERS = ("reinterpolate", "midpoint", "euler")

    def __init__(
        self,
        sigma_min: float = 1e-3,
        steps: int = 5,
        solver: str = "reinterpolate",
        seed_blend: float = 0.5,
    ) -> None:
        if solver not in self.SOLVERS:
            raise ValueError(f"solver must be one of {self.SOLVERS}, got {solver!r}")
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        if not 0.0 <= seed_blend <= 1.0:
            raise ValueError(f"seed_blend must be in [0, 1], got {seed_blend}")
        self.sigma_min, self.steps, self.solver = sigma_min, steps, solver
        self.seed_blend = seed_blend

    @property
    def config(self) -> dict[str, float | int | str]:
        """The constructor arguments (saved in generator checkpoints)."""
        return {
            "sigma_min": self.sigma_min,
            "steps": self.steps,
            "solver": self.solver,
            "seed_blend": self.seed_blend,
        }

    def _bcast(self, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        return t.reshape(-1, *([1] * (like.ndim - 1)))

    def interpolate(self, x0: torch.Tensor, x1: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """``x_t`` for noise ``x0``, data ``x1`` (both ``(B, ...)``) and times ``t`` ``(B,)``."""
        t = self._bcast(t, x1)
        return (1 - (1 - self.sigma_min) * t) * x0 + t * x1

    def velocity(self, x_t: torch.Tensor, x1_hat: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        t = self._bcast(t, x_t)
        return (x1_hat - (1 - self.sigma_min) * x_t) / (1 - (1 - self.sigma_min) * t)

    def sample_times(
        self, batch: int, device: torch.device, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        return torch.rand(batch, device=device, generator=generator)

    @torch.no_grad()
    def sample(
        self,
        denoise: Denoiser,
        shape: tuple[int, ...],
        device: torch.device | str = "cpu",
        generator: torch.Generator | None = None,
        steps: int | None = None,
        solver: str | None = None,
        seed: torch.Tensor | None = None,
        x0: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Integrate from noise of ``shape`` ``(B, T, D)``; returns the sample at ``t = 1``.

        ``seed`` ``(B, S, D)``, in the network's space, is what every prediction's first ``S``
        frames are blended towards (``seed_blend``); ``None``: no blending. ``x0``: the initial
        noise ``shape`` (``None``: drawn from ``generator``), e.g. to follow another sampler from
        the same noise.
        """
        steps, solver = steps or self.steps, solver or self.solver
        if solver not in self.SOLVERS:
            raise ValueError(f"solver must be one of {self.SOLVERS}, got {solver!r}")
        if seed is not None and self.seed_blend > 0:
            frames, weight, raw_denoise = seed.shape[1], self.seed_blend, denoise

            def denoise(x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
                x1_hat = raw_denoise(x_t, t).clone()
                x1_hat[:, :frames] = torch.lerp(x1_hat[:, :frames], seed.to(x1_hat.dtype), weight)
                return x1_hat

        if x0 is None:
            x0 = torch.randn(shape, device=device, generator=generator)
        elif tuple(x0.shape) != tuple(shape):
            raise ValueError(f"x0 has shape {tuple(x0.shape)}, the sample {tuple(shape)}")
        batch, dt = shape[0], 1.0 / steps

        def at(time: float) -> torch.Tensor:
            return torch.full((batch,), time, device=device)

        x = x0
        if solver == "reinterpolate":
            x1_hat = x0
            for k in range(steps):
                t_mid, t_end = (k + 0.5) * dt, (k + 1) * dt
                x1_hat = denoise(x, at(k * dt))
                x = self.interpolate(x0, x1_hat, at(t_mid))
                x1_hat = denoise(x, at(t_mid))
                x = self.interpolate(x0, x1_hat, at(t_end))
            return x1_hat
        for k in range(steps):
            t = at(k * dt)
            v = self.velocity(x, denoise(x, t), t)
            if solver == "midpoint":
                x_mid, t_mid = x + 0.5 * dt * v, t + 0.5 * dt
                v = self.velocity(x_mid, denoise(x_mid, t_mid), t_mid)
            x = x + dt * v
        return x


def savgol_smooth(
    frames: torch.Tensor, window_length: int = 7, polyorder: int = 2, start: int = 0
) -> torch.Tensor:
    """Savitzky-Golay smoothing along time of ``frames (B, T, C)`` from frame ``start`` on.

    As the official GlobalDiff code filters each generated window: every channel of
    ``frames[:, start:]`` is convolved with ``scipy.signal.savgol_coeffs(window_length,
    polyorder)``, and only the frames whose whole window lies inside that range are replaced, so
    the first and last ``window_length // 2`` frames of the range keep their values. Returns a new
    tensor; a range shorter than the window is returned unchanged.
    """
    from scipy.signal import savgol_coeffs

    if window_length % 2 != 1 or window_length <= polyorder:
        raise ValueError(
            f"window_length must be odd and > polyorder, got {window_length}, {polyorder}"
        )
    out = frames.clone()
    part = frames[:, start:]
    if part.shape[1] < window_length:
        return out
    kernel = torch.as_tensor(savgol_coeffs(window_length, polyorder), dtype=frames.dtype)
    batch, length, channels = part.shape
    signal = part.transpose(1, 2).reshape(batch * channels, 1, length)
    smooth = torch.nn.functional.conv1d(signal, kernel.to(frames.device).flip(0)[None, None])
    half = window_length // 2
    out[:, start + half : start + length - half] = smooth.reshape(batch, channels, -1).transpose(
        1, 2
    )
    return out


def _window_plan(inputs: torch.Tensor, window: int, overlap: int):
    """Pad ``inputs (B, T, F)`` by repeating the last frame so whole windows of ``window`` frames,
    starting every ``window - overlap``, cover it. Returns (padded inputs, hop, number of windows,
    cross-fade weights ``(1, overlap, 1)`` rising from 0 to 1, exclusive)."""
    batch, total, _ = inputs.shape
    if total < 1:
        raise ValueError("the input has no frames")
    hop = window - overlap
    num_windows = max(1, -(-(total - overlap) // hop))
    padded_length = overlap + num_windows * hop
    if padded_length > total:
        inputs = torch.cat((inputs, inputs[:, -1:].expand(batch, padded_length - total, -1)), dim=1)
    fade = torch.linspace(0, 1, overlap + 2, device=inputs.device)[1:-1].reshape(1, -1, 1)
    return inputs, hop, num_windows, fade


WindowGenerator = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
# (audio window (B, W, F), seed (B, S, D)) -> motion window (B, W, D), seed frames included


JOINS = ("average", "crossfade")


def stream_windows(
    generate_window: WindowGenerator,
    audio: torch.Tensor,
    seed: torch.Tensor,
    window: int = 60,
    seed_frames: int = 8,
    progress: bool = False,
    join: str = "average",
    postprocess: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> torch.Tensor:
    """Generate motion for audio of any length, window by window.

    ``audio`` ``(B, T, F)``, ``seed`` ``(B, S, D)`` (the frames before or at the start), returns
    ``(B, T, D)``, exactly ``T`` frames. Each window of ``window`` frames starts ``window -
    seed_frames`` after the previous one and is seeded with that one's last ``seed_frames`` frames.
    ``postprocess`` (e.g. smoothing and re-orthonormalisation) runs on every generated window
    before its frames are kept and before the next seed is taken from it.

    ``join`` says how a window's first ``seed_frames`` frames meet the previous window's last ones:
    ``"average"`` (the official code) takes their 50/50 mean, and keeps the first window's own
    frames (its sampler already blended them with the given seed); ``"crossfade"`` fades linearly
    from the previous frames (or the given seed) to the new ones. Audio shorter than a window (or a
    last window running past the end) is padded by repeating its last frame, and the output is
    cropped to ``T``.
    """
    if not 0 < seed_frames < window:
        raise ValueError(f"seed_frames must be in [1, window), got {seed_frames}, window {window}")
    if seed.shape[1] != seed_frames:
        raise ValueError(f"seed must have {seed_frames} frames, got {seed.shape[1]}")
    if join not in JOINS:
        raise ValueError(f"join must be one of {JOINS}, got {join!r}")
    batch, total, _ = audio.shape
    audio, hop, num_windows, fade = _window_plan(audio, window, seed_frames)
    if join == "average":
        fade = torch.full_like(fade, 0.5)
    out = torch.empty(batch, audio.shape[1], seed.shape[-1], device=audio.device, dtype=seed.dtype)
    out[:, :seed_frames] = seed
    from tqdm.auto import tqdm

    for k in tqdm(range(num_windows), desc="generating", unit="window", disable=not progress):
        start = k * hop
        current_seed = out[:, start : start + seed_frames].clone()
        motion = generate_window(audio[:, start : start + window], current_seed)
        if postprocess is not None:
            motion = postprocess(motion)
        head = motion[:, :seed_frames]
        if not (join == "average" and k == 0):
            head = torch.lerp(current_seed, head, fade)
        out[:, start : start + seed_frames] = head
        out[:, start + seed_frames : start + window] = motion[:, seed_frames:]
    return out[:, :total]


def overlap_windows(
    fn: Callable[[torch.Tensor], torch.Tensor],
    inputs: torch.Tensor,
    window: int = 60,
    overlap: int = 8,
) -> torch.Tensor:
    """Apply a per-window model ``(B, W, F) -> (B, W, D)`` to inputs ``(B, T, F)`` of any length.

    Windows start every ``window - overlap`` frames and are cross-faded over the overlap, so a
    model trained on fixed windows (the face branch) runs on long audio without seams.
    """
    batch, total, _ = inputs.shape
    inputs, hop, num_windows, fade = _window_plan(inputs, window, overlap)
    out = None
    for k in range(num_windows):
        start = k * hop
        piece = fn(inputs[:, start : start + window])
        if out is None:
            out = piece.new_empty(batch, inputs.shape[1], piece.shape[-1])
            out[:, :window] = piece
            continue
        out[:, start : start + overlap] = (1 - fade) * out[
            :, start : start + overlap
        ] + fade * piece[:, :overlap]
        out[:, start + overlap : start + window] = piece[:, overlap:]
    return out[:, :total]
