"""The GlobalDiff generator network: two streams of adaLN transformer blocks predicting ``x1``.

One stream predicts the hands (joints 25-54, 180 values per frame), the other the body (joints
0-24 and the root translation, 153 values). Both read the whole noisy frame, so each knows what the
other part is doing. With ``expression_dim > 0`` the predicted face expressions of each frame are
concatenated to the noisy frame at both streams' input, as the paper (and the official code) do.
The audio features are projected in frame by frame, and positional encodings are added. The flow
time and the speaker embedding make the conditioning vector that modulates every block's norms.
Each block cross-attends to the 8 seed frames. For classifier-free guidance, dropped samples swap
the network's ``droppable`` parts of the condition (the speaker alone in the official recipe; or
audio, speaker and seed) for learned null embeddings; only those parts have one.

Paper size (6 blocks per stream, width 384, 8 heads) has about 43M parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..representation import MOTION_DIM
from .blocks import AdaLNBlock, RecordsArguments, sinusoidal_encoding

__all__ = [
    "CONDITION_PARTS",
    "FlowNetwork",
    "GeneratorCondition",
    "TwoStreamFlowNet",
    "body_hand_split",
]

# The parts of the condition that classifier-free guidance can drop.
CONDITION_PARTS = ("audio", "speaker", "seed")

_HAND_SLICE = slice(25 * 6, 55 * 6)  # 150:330


def body_hand_split(frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Frames ``(..., 333)`` -> body ``(..., 153)`` (joints 0-24 + translation), hands ``(..., 180)``."""
    body = torch.cat((frames[..., : _HAND_SLICE.start], frames[..., _HAND_SLICE.stop :]), dim=-1)
    return body, frames[..., _HAND_SLICE]


def body_hand_merge(body: torch.Tensor, hands: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`body_hand_split`."""
    cut = _HAND_SLICE.start
    return torch.cat((body[..., :cut], hands, body[..., cut:]), dim=-1)


@dataclass
class GeneratorCondition:
    """Everything that stays fixed across the solver steps of one window, computed once."""

    audio: torch.Tensor  # (B, T, D) projected audio + positional encoding
    speaker: torch.Tensor  # (B, D)
    memory: torch.Tensor  # (B, S, D) encoded seed frames
    expressions: torch.Tensor | None = None  # (B, T, E) face expressions fed to the streams


class _Stream(nn.Module):
    def __init__(
        self, out_dim: int, width: int, depth: int, heads: int, dropout: float, in_dim: int
    ) -> None:
        super().__init__()
        self.input = nn.Linear(in_dim, width)
        self.blocks = nn.ModuleList(AdaLNBlock(width, heads, dropout=dropout) for _ in range(depth))
        self.final_norm = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.final_modulation = nn.Sequential(nn.SiLU(), nn.Linear(width, 2 * width))
        self.output = nn.Linear(width, out_dim)
        nn.init.zeros_(self.final_modulation[-1].weight)
        nn.init.zeros_(self.final_modulation[-1].bias)

    def forward(
        self, x_t: torch.Tensor, context: torch.Tensor, cond: torch.Tensor, memory: torch.Tensor
    ) -> torch.Tensor:
        h = self.input(x_t) + context
        for block in self.blocks:
            h = block(h, cond, memory)
        shift, scale = self.final_modulation(cond)[:, None].chunk(2, dim=-1)
        return self.output(self.final_norm(h) * (1 + scale) + shift)


class FlowNetwork(nn.Module):
    """What every generator network is to :class:`~globaldiff.lightning.GlobalDiffModule`:
    ``condition`` encodes what stays fixed over one window's solver steps (audio, speaker, seed,
    expressions; ``drop`` marks the samples whose ``droppable`` parts guidance drops), ``denoise``
    predicts ``x1`` from ``x_t`` at time ``t``, and ``forward`` is both. Subclasses set
    ``expression_dim`` and ``droppable``."""

    expression_dim: int = 0
    droppable: tuple[str, ...] = ()

    def condition(self, audio, speaker, seed, drop=None, expressions=None):
        raise NotImplementedError

    def denoise(self, x_t: torch.Tensor, t: torch.Tensor, condition) -> torch.Tensor:
        raise NotImplementedError

    def check_expressions(self, expressions: torch.Tensor | None) -> None:
        """Refuse expressions of another width than the network takes (or none where it needs them)."""
        if self.expression_dim and (
            expressions is None or expressions.shape[-1] != self.expression_dim
        ):
            raise ValueError(
                f"this network takes {self.expression_dim} expression channels per frame, got "
                f"{None if expressions is None else tuple(expressions.shape)}"
            )

    def forward(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        audio: torch.Tensor,
        speaker: torch.Tensor,
        seed: torch.Tensor,
        drop: torch.Tensor | None = None,
        expressions: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``x_t (B, T, 333)``, ``t (B,)``, ``audio (B, T, F)``, ``speaker (B,)``, ``seed (B, S,
        333)`` -> ``x1_hat (B, T, 333)``."""
        return self.denoise(x_t, t, self.condition(audio, speaker, seed, drop, expressions))


class TwoStreamFlowNet(RecordsArguments, FlowNetwork):
    """``x1_hat = f(x_t, t, audio, speaker, seed)``, all motion in normalised space ``(B, T, 333)``.

    Args:
        audio_dim: audio feature channels ``F``.
        num_speakers: size of the speaker table (BEAT2 ids go up to 30: 31 rows, id 0 unused).
        width, depth, heads: per stream.
        expression_dim: face expression channels concatenated to the streams' input (100, the
            paper's; 0: none, the streams see motion alone).
        droppable: the parts of the condition that guidance drops (``CONDITION_PARTS``); the
            official code drops the speaker id alone.
    """

    def __init__(
        self,
        audio_dim: int,
        num_speakers: int = 31,
        width: int = 384,
        depth: int = 6,
        heads: int = 8,
        dropout: float = 0.0,
        max_frames: int = 512,
        expression_dim: int = 100,
        droppable: tuple[str, ...] | list[str] = ("speaker",),
    ) -> None:
        super().__init__()
        droppable = tuple(droppable)
        unknown = set(droppable) - set(CONDITION_PARTS)
        if unknown or not droppable:
            raise ValueError(
                f"droppable must be a non-empty subset of {CONDITION_PARTS}, got {droppable}"
            )
        self.expression_dim, self.droppable = expression_dim, droppable
        self.width, self.max_frames = width, max_frames
        self.audio_proj = nn.Sequential(
            nn.Linear(audio_dim, width), nn.GELU(approximate="tanh"), nn.Linear(width, width)
        )
        self.seed_proj = nn.Linear(MOTION_DIM, width)
        self.speaker_embedding = nn.Embedding(num_speakers, width)
        self.time_mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))
        # Learned stand-ins for a dropped condition (classifier-free guidance), only for the parts
        # that are dropped: a parameter that never gets a gradient would stall DDP.
        self.nulls = nn.ParameterDict(
            {part: nn.Parameter(torch.zeros(width)) for part in droppable}
        )
        self.register_buffer(
            "positions", sinusoidal_encoding(torch.arange(max_frames), width), persistent=False
        )
        in_dim = MOTION_DIM + expression_dim
        self.body = _Stream(MOTION_DIM - 180, width, depth, heads, dropout, in_dim)
        self.hands = _Stream(180, width, depth, heads, dropout, in_dim)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        # Weights saved before the null embeddings moved into ``nulls`` name them null_<part>.
        for part in CONDITION_PARTS:
            old = f"{prefix}null_{part}"
            if old in state_dict:
                state_dict[f"{prefix}nulls.{part}"] = state_dict.pop(old)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def condition(
        self,
        audio: torch.Tensor,
        speaker: torch.Tensor,
        seed: torch.Tensor,
        drop: torch.Tensor | None = None,
        expressions: torch.Tensor | None = None,
    ) -> GeneratorCondition:
        """Encode ``audio (B, T, F)``, ``speaker (B,)``, ``seed (B, S, 333)`` and, when the network
        takes them, ``expressions (B, T, E)``; ``drop (B,)`` bool marks samples whose
        ``droppable`` parts are replaced by the null embeddings."""
        frames = audio.shape[1]
        if frames > self.max_frames:
            raise ValueError(f"windows of {frames} frames exceed max_frames={self.max_frames}")
        self.check_expressions(expressions)
        audio_h = self.audio_proj(audio)
        speaker_h = self.speaker_embedding(speaker)
        positions = self.positions.to(audio_h.dtype)  # the network may run in bfloat16
        memory = self.seed_proj(seed) + positions[: seed.shape[1]]
        if drop is not None:
            keep = (~drop).to(audio_h.dtype)
            nulls = self.nulls
            if "audio" in nulls:
                audio_h = keep[:, None, None] * audio_h + (1 - keep)[:, None, None] * nulls["audio"]
            if "speaker" in nulls:
                speaker_h = keep[:, None] * speaker_h + (1 - keep)[:, None] * nulls["speaker"]
            if "seed" in nulls:
                memory = keep[:, None, None] * memory + (1 - keep)[:, None, None] * nulls["seed"]
        return GeneratorCondition(
            audio=audio_h + positions[:frames],
            speaker=speaker_h,
            memory=memory,
            expressions=expressions.to(audio_h.dtype) if self.expression_dim else None,
        )

    def denoise(
        self, x_t: torch.Tensor, t: torch.Tensor, condition: GeneratorCondition
    ) -> torch.Tensor:
        """``x_t (B, T, 333)``, ``t (B,)`` -> ``x1_hat (B, T, 333)``."""
        time_code = sinusoidal_encoding(t * 1000.0, self.width).to(x_t.dtype)
        cond = self.time_mlp(time_code) + condition.speaker
        inputs = x_t
        if condition.expressions is not None:
            inputs = torch.cat((x_t, condition.expressions), dim=-1)
        body = self.body(inputs, condition.audio, cond, condition.memory)
        hands = self.hands(inputs, condition.audio, cond, condition.memory)
        return body_hand_merge(body, hands)
