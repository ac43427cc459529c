"""The multi-scale motion VAE whose encoder defines the latent constraint ``L_m``.

GlobalDiff constrains the generator at three levels: joints (positions, anchors), structure (bone
directions) and *motion* (``L_m``): the generated and the ground-truth windows must have the same
latent codes under a pretrained, frozen motion encoder. This module is that encoder, together with
the decoder it is pretrained with. Only the encoder means are used by ``L_m``
(:meth:`MultiScaleMotionVAE.latent_means`); the decoder exists so the latents are forced to carry
the whole motion.

Architecture (``x`` normalised motion ``(B, T, D)``, ``T`` divisible by 4; ``W`` = ``width``,
``C`` = ``latent_dim``)::

    encoder:
      x (B, T, D) -> conv in_proj -> res                                   (B, W, T)
        -> down 2x -> res -> transformer -> linear head -> mu, logvar      (B, T/2, C)
        -> down 2x -> res -> transformer -> linear head -> mu, logvar      (B, T/4, C)
    decoder:
      z4 (B, T/4, C) -> 1x1 conv -> res -> up 2x                           (B, W, T/2)
        concat with 1x1 conv(z2 (B, T/2, C)) -> 1x1 merge -> res -> transformer
        -> up 2x -> res -> conv out_proj                                   (B, T, D)

The two scales are hierarchical (the 4x features are computed from the 2x ones), so the coarse
code summarises longer-range dynamics (about 4 frames per step, 7.5 steps per second at 30 fps)
and the fine code the detail on top of it. Temporal resampling is by strided convolutions (kernel
4, stride 2, padding 1: exactly ``T -> T/2`` for even ``T``, e.g. 60 -> 30 -> 15) and by
nearest-neighbour upsampling followed by a convolution (no transposed-convolution checkerboard
artefacts). Every convolution is "same"-padded, so any ``T`` divisible by 4 works.
Transformers run on ``(B, T_s, W)`` with sinusoidal encodings of the frame time (in original
frames, so both scales share one time axis); convolutions run on ``(B, W, T_s)``.

The default settings (``width=256``, ``latent_dim=128``, ``depth=2``) give about 7.3 M parameters
(2.0 M at ``width=128``).
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

from .blocks import RecordsArguments, sinusoidal_encoding

__all__ = ["MultiScaleMotionVAE"]

# Latent scales, as temporal downsampling factors, finest first. ``encode`` returns one
# ``(mu, logvar)`` pair per entry and ``decode`` expects the latents in the same order.
SCALES = (2, 4)

# Bounds on log-variances: keeps exp(logvar) finite early in training (as in latent diffusion).
_LOGVAR_RANGE = (-30.0, 20.0)


def _groups(channels: int) -> int:
    """Group count for GroupNorm: up to 8 groups, always a divisor of ``channels``."""
    return math.gcd(8, channels)


class ResBlock1d(nn.Module):
    """Pre-norm residual block of two "same" 1D convolutions over time: ``(B, W, T) -> (B, W, T)``."""

    def __init__(self, width: int, dropout: float = 0.0, kernel_size: int = 3) -> None:
        super().__init__()
        padding = kernel_size // 2
        self.body = nn.Sequential(
            nn.GroupNorm(_groups(width), width),
            nn.SiLU(),
            nn.Conv1d(width, width, kernel_size, padding=padding),
            nn.GroupNorm(_groups(width), width),
            nn.SiLU(),
            nn.Dropout(dropout),
            nn.Conv1d(width, width, kernel_size, padding=padding),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class Downsample1d(nn.Module):
    """Strided convolution, ``(B, W, T) -> (B, W, T/2)`` (exact for even ``T``)."""

    def __init__(self, width: int) -> None:
        super().__init__()
        self.conv = nn.Conv1d(width, width, kernel_size=4, stride=2, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x)


class Upsample1d(nn.Module):
    """Nearest-neighbour 2x then a "same" convolution, ``(B, W, T) -> (B, W, 2T)``."""

    def __init__(self, width: int) -> None:
        super().__init__()
        self.conv = nn.Conv1d(width, width, kernel_size=3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(nn.functional.interpolate(x, scale_factor=2.0, mode="nearest"))


class TemporalTransformer(nn.Module):
    """Pre-norm transformer encoder over frames with sinusoidal time encodings.

    ``x (B, W, T_s)`` (conv layout) -> ``(B, W, T_s)``; ``stride`` is the scale's downsampling
    factor, so position ``i`` is encoded as frame ``i * stride`` of the original sequence.
    """

    def __init__(self, width: int, heads: int, depth: int, dropout: float, stride: int) -> None:
        super().__init__()
        layer = nn.TransformerEncoderLayer(
            width,
            heads,
            dim_feedforward=2 * width,
            dropout=dropout,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        # Nested tensors only help with padding masks, which windows never have; disabling them
        # also silences the warning that norm_first layers cannot use them.
        self.layers = nn.TransformerEncoder(
            layer, depth, norm=nn.LayerNorm(width), enable_nested_tensor=False
        )
        self.width, self.stride = width, stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        frames = torch.arange(x.shape[-1], device=x.device) * self.stride
        h = x.transpose(1, 2) + sinusoidal_encoding(frames, self.width).to(x.dtype)
        return self.layers(h).transpose(1, 2)


class MultiScaleMotionVAE(RecordsArguments, nn.Module):
    """Two-scale convolutional-transformer VAE over normalised motion windows.

    Args:
        motion_dim: channels per frame (333: 55 rotations in 6D + root translation).
        width: hidden channels of every convolution and transformer.
        latent_dim: channels of each latent code (both scales).
        depth: transformer layers per transformer (three transformers: encoder 2x, encoder 4x,
            decoder 2x).
        heads: attention heads (must divide ``width``).
        dropout: dropout in the residual blocks and transformers.

    ``config`` holds these arguments, so the network can be rebuilt from a checkpoint's
    hyperparameters (``MultiScaleMotionVAE(**vae.config)``).
    """

    def __init__(
        self,
        motion_dim: int = 333,
        width: int = 256,
        latent_dim: int = 128,
        depth: int = 2,
        heads: int = 4,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if width % heads:
            raise ValueError(f"width ({width}) must be divisible by heads ({heads})")
        self.motion_dim, self.latent_dim = motion_dim, latent_dim

        # Learned replacement of masked input frames (masked-frame training), in normalised space.
        # Zero init: a masked frame starts as "the mean pose".
        self.mask_token = nn.Parameter(torch.zeros(motion_dim))

        # ------------------------------------------------------------ encoder
        self.in_proj = nn.Conv1d(motion_dim, width, kernel_size=3, padding=1)
        self.enc_full = ResBlock1d(width, dropout)
        self.enc_down2 = Downsample1d(width)
        self.enc_res2 = ResBlock1d(width, dropout)
        self.enc_attn2 = TemporalTransformer(width, heads, depth, dropout, stride=2)
        self.enc_down4 = Downsample1d(width)
        self.enc_res4 = ResBlock1d(width, dropout)
        self.enc_attn4 = TemporalTransformer(width, heads, depth, dropout, stride=4)
        # One linear head per scale -> (mu, logvar), applied per latent step.
        self.heads = nn.ModuleList(nn.Linear(width, 2 * latent_dim) for _ in SCALES)

        # ------------------------------------------------------------ decoder
        self.dec_in4 = nn.Conv1d(latent_dim, width, kernel_size=1)
        self.dec_res4 = ResBlock1d(width, dropout)
        self.dec_up2 = Upsample1d(width)
        self.dec_in2 = nn.Conv1d(latent_dim, width, kernel_size=1)
        # Concatenation (not a sum) lets the decoder weigh coarse context against fine latents.
        self.dec_merge2 = nn.Conv1d(2 * width, width, kernel_size=1)
        self.dec_res2 = ResBlock1d(width, dropout)
        self.dec_attn2 = TemporalTransformer(width, heads, depth, dropout, stride=2)
        self.dec_up1 = Upsample1d(width)
        self.dec_res1 = ResBlock1d(width, dropout)
        self.out_norm = nn.GroupNorm(_groups(width), width)
        self.out_proj = nn.Conv1d(width, motion_dim, kernel_size=3, padding=1)

    # ------------------------------------------------------------------ helpers
    def _check_motion(self, x: torch.Tensor) -> None:
        if x.ndim != 3 or x.shape[-1] != self.motion_dim:
            raise ValueError(
                f"motion must have shape (B, T, {self.motion_dim}), got {tuple(x.shape)}"
            )
        if x.shape[1] == 0 or x.shape[1] % SCALES[-1]:
            raise ValueError(
                f"the number of frames must be a positive multiple of {SCALES[-1]}, got {x.shape[1]}"
            )

    def _gaussian(self, head: nn.Linear, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Conv features ``(B, W, T_s)`` -> ``mu``, ``logvar`` ``(B, T_s, C)``."""
        mu, logvar = head(h.transpose(1, 2)).chunk(2, dim=-1)
        return mu, logvar.clamp(*_LOGVAR_RANGE)

    # ------------------------------------------------------------------ API
    def encode(
        self, x: torch.Tensor, frame_mask: torch.Tensor | None = None
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Posterior parameters at both scales.

        Args:
            x: normalised motion ``(B, T, D)``, ``T`` divisible by 4.
            frame_mask: optional bool ``(B, T)``; frames where it is True are replaced by the
                learned mask token before encoding (masked-frame training).

        Returns:
            ``[(mu, logvar) (B, T/2, C), (mu, logvar) (B, T/4, C)]``.
        """
        self._check_motion(x)
        if frame_mask is not None:
            if frame_mask.shape != x.shape[:2]:
                raise ValueError(
                    f"frame_mask must have shape {tuple(x.shape[:2])}, got {tuple(frame_mask.shape)}"
                )
            # torch.where (not indexing) keeps the token in the graph even when nothing is masked,
            # so DDP never sees it as an unused parameter.
            x = torch.where(frame_mask[..., None], self.mask_token.to(x.dtype), x)
        h = self.enc_full(self.in_proj(x.transpose(1, 2)))  # (B, W, T)
        h2 = self.enc_attn2(self.enc_res2(self.enc_down2(h)))  # (B, W, T/2)
        h4 = self.enc_attn4(self.enc_res4(self.enc_down4(h2)))  # (B, W, T/4)
        return [self._gaussian(head, f) for head, f in zip(self.heads, (h2, h4), strict=True)]

    def decode(self, latents: list[torch.Tensor]) -> torch.Tensor:
        """Latents ``[z2 (B, T/2, C), z4 (B, T/4, C)]`` -> normalised motion ``(B, T, D)``."""
        if len(latents) != len(SCALES):
            raise ValueError(f"decode expects {len(SCALES)} latents (2x, 4x), got {len(latents)}")
        z2, z4 = latents
        if z2.shape[-1] != self.latent_dim or z4.shape[-1] != self.latent_dim:
            raise ValueError(
                f"latents must have {self.latent_dim} channels, got {tuple(z2.shape)}, {tuple(z4.shape)}"
            )
        if z2.shape[:2] != (z4.shape[0], 2 * z4.shape[1]):
            raise ValueError(
                f"the 2x latents must be twice as long as the 4x ones, got {tuple(z2.shape)} and {tuple(z4.shape)}"
            )
        d4 = self.dec_res4(self.dec_in4(z4.transpose(1, 2)))  # (B, W, T/4)
        d2 = torch.cat((self.dec_up2(d4), self.dec_in2(z2.transpose(1, 2))), dim=1)  # (B, 2W, T/2)
        d2 = self.dec_attn2(self.dec_res2(self.dec_merge2(d2)))  # (B, W, T/2)
        d1 = self.dec_res1(self.dec_up1(d2))  # (B, W, T)
        out = self.out_proj(nn.functional.silu(self.out_norm(d1)))  # (B, D, T)
        return out.transpose(1, 2)

    def forward(
        self, x: torch.Tensor, sample: bool = True, frame_mask: torch.Tensor | None = None
    ) -> dict[str, Any]:
        """Encode, draw (or take the means of) the latents, decode.

        Args:
            x: normalised motion ``(B, T, D)``.
            sample: reparameterised sample ``z = mu + exp(logvar / 2) * eps`` if True, else
                ``z = mu`` (validation, deterministic reconstruction).
            frame_mask: optional bool ``(B, T)``, see :meth:`encode`.

        Returns:
            ``{"recon": (B, T, D), "mu": [..], "logvar": [..], "z": [..]}``, the lists holding one
            ``(B, T/s, C)`` tensor per scale (2x, 4x).
        """
        posteriors = self.encode(x, frame_mask)
        mus = [mu for mu, _ in posteriors]
        logvars = [logvar for _, logvar in posteriors]
        if sample:
            zs = [mu + torch.exp(0.5 * logvar) * torch.randn_like(mu) for mu, logvar in posteriors]
        else:
            zs = mus
        return {"recon": self.decode(zs), "mu": mus, "logvar": logvars, "z": zs}

    def latent_means(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Encoder means ``[(B, T/2, C), (B, T/4, C)]`` of normalised motion ``x (B, T, D)``.

        These are what ``L_m`` compares between generated and ground-truth motion.
        """
        return [mu for mu, _ in self.encode(x)]

    @staticmethod
    def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
        """``KL(N(mu, exp(logvar)) || N(0, I))`` averaged over every latent element (scalar)."""
        return 0.5 * (mu.square() + logvar.exp() - 1.0 - logvar).mean()
