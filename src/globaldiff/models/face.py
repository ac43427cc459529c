"""The face branch: a shallow transformer encoder from audio features and speaker to FLAME expressions."""

from __future__ import annotations

import torch
from torch import nn

from .blocks import RecordsArguments, sinusoidal_encoding

__all__ = ["FaceTransformer"]


class FaceTransformer(RecordsArguments, nn.Module):
    """``audio (B, T, F)``, ``speaker (B,)`` -> normalised expression coefficients ``(B, T, 100)``.

    Deterministic regression (the face is strongly determined by the speech), trained with MSE
    jointly with the generator or on its own.
    """

    def __init__(
        self,
        audio_dim: int,
        num_speakers: int = 31,
        width: int = 256,
        depth: int = 2,
        heads: int = 4,
        expression_dim: int = 100,
        dropout: float = 0.1,
        max_frames: int = 512,
    ) -> None:
        super().__init__()
        self.audio_proj = nn.Linear(audio_dim, width)
        self.speaker_embedding = nn.Embedding(num_speakers, width)
        self.register_buffer(
            "positions", sinusoidal_encoding(torch.arange(max_frames), width), persistent=False
        )
        layer = nn.TransformerEncoderLayer(
            width, heads, 4 * width, dropout=dropout, batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, depth, enable_nested_tensor=False)
        self.output = nn.Linear(width, expression_dim)

    def forward(self, audio: torch.Tensor, speaker: torch.Tensor) -> torch.Tensor:
        h = (
            self.audio_proj(audio)
            + self.speaker_embedding(speaker)[:, None]
            + self.positions[: audio.shape[1]]
        )
        return self.output(self.encoder(h))
