"""The FGD evaluator: a motion autoencoder whose encoder features define the Frechet Gesture Distance.

It is trained on its own (``globaldiff-train task=evaluator``) on every training speaker, never shared
with the VAE of ``L_m``, so the generator is never optimised against its own metric. Input is the
55 joint rotations in *local* 6D (330 values per frame) whatever representation a generator
uses, so global and local models are measured with the same ruler.

Like EMAGE's ``AESKConv_240_100`` (the encoder of the BEAT2 tables), the encoder runs over a whole
sequence and halves time four times, so it gives **one feature row per 16 frames**, each with the
context of its neighbours (receptive field of about 3 s): a 64 s recording gives 119 rows, where
32-frame chunks gave 59, and the rows describe motion in context rather than isolated snippets.
"""

from __future__ import annotations

import torch
from torch import nn

from .blocks import RecordsArguments

__all__ = ["EVALUATOR_INPUT_DIM", "ROW_FRAMES", "MotionAutoencoder"]

EVALUATOR_INPUT_DIM = 330
# Frames per feature row: 2 ** downsamplings.
ROW_FRAMES = 16


class _ResidualConv(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv1d(channels, channels, 3, padding=1), nn.LeakyReLU(0.2),
            nn.Conv1d(channels, channels, 3, padding=1),
        )  # fmt: skip

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class MotionAutoencoder(RecordsArguments, nn.Module):
    """``(B, T, 330)`` local 6D (as the evaluator module normalises it) -> features
    ``(B, T // 16, feature_dim)`` -> reconstruction ``(B, T, 330)``; ``T`` a multiple of 16.

    Encoder: a convolution, then four times (residual block, stride-2 convolution), then a 1x1
    projection to ``feature_dim`` channels; the decoder mirrors it with transposed convolutions.
    """

    def __init__(
        self, input_dim: int = EVALUATOR_INPUT_DIM, width: int = 128, feature_dim: int = 16
    ) -> None:
        super().__init__()
        self.feature_dim = int(feature_dim)
        self.row_frames = ROW_FRAMES
        layers: list[nn.Module] = [nn.Conv1d(input_dim, width, 3, padding=1), nn.LeakyReLU(0.2)]
        for _ in range(4):
            layers += [
                _ResidualConv(width),
                nn.Conv1d(width, width, 4, stride=2, padding=1),
                nn.LeakyReLU(0.2),
            ]
        layers += [nn.Conv1d(width, feature_dim, 1)]
        self.encoder = nn.Sequential(*layers)
        up: list[nn.Module] = [nn.Conv1d(feature_dim, width, 1), nn.LeakyReLU(0.2)]
        for _ in range(4):
            up += [
                nn.ConvTranspose1d(width, width, 4, stride=2, padding=1),
                nn.LeakyReLU(0.2),
                _ResidualConv(width),
            ]
        up += [nn.Conv1d(width, input_dim, 3, padding=1)]
        self.decoder = nn.Sequential(*up)

    def _check(self, frames: torch.Tensor) -> None:
        if frames.ndim != 3 or frames.shape[1] % self.row_frames:
            raise ValueError(
                f"evaluator input must be (B, T, {self.config['input_dim']}) with T a multiple of "
                f"{self.row_frames}, got shape {tuple(frames.shape)}"
            )

    def features(self, frames: torch.Tensor) -> torch.Tensor:
        """``(B, T, input_dim)`` -> ``(B, T // 16, feature_dim)``."""
        self._check(frames)
        return self.encoder(frames.transpose(1, 2)).transpose(1, 2)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        self._check(frames)
        return self.decoder(self.encoder(frames.transpose(1, 2))).transpose(1, 2)
