"""Building blocks shared by the networks: the record of their constructor arguments,
normalisation, positional and time encodings, and the adaptive-layer-norm transformer block of
the generator."""

from __future__ import annotations

import functools
import inspect
import math
from typing import Any

import torch
from torch import nn

__all__ = ["AdaLNBlock", "Normalizer", "RecordsArguments", "attend", "sinusoidal_encoding"]


def _plain(value: Any) -> Any:
    """A constructor argument as plain data (a checkpoint's hyper-parameters, a YAML file)."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(value, DictConfig | ListConfig):
        return OmegaConf.to_container(value, resolve=True)
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


class RecordsArguments:
    """A network that knows how it was built: :attr:`config` is its constructor's arguments,
    defaults included, as plain data, recorded when the constructor returns. LightningModules
    save it in their hyper-parameters (``network_config``, ``vae_config``, ...), so a checkpoint
    rebuilds the same network, and no network lists its arguments a second time by hand."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is None:
            return
        signature = inspect.signature(init)
        if any(
            p.kind is p.VAR_POSITIONAL or p.kind is p.VAR_KEYWORD
            for p in signature.parameters.values()
        ):
            raise TypeError(f"{cls.__name__}: a recorded constructor takes named arguments only")

        @functools.wraps(init)
        def recording_init(self, *args: Any, **kw: Any) -> None:
            init(self, *args, **kw)
            if type(self).__init__ is recording_init:  # the built class's own arguments
                bound = signature.bind(self, *args, **kw)
                bound.apply_defaults()
                arguments = list(bound.arguments.items())[1:]  # without self
                object.__setattr__(self, "_arguments", {k: _plain(v) for k, v in arguments})

        cls.__init__ = recording_init

    @property
    def config(self) -> dict[str, Any]:
        """The constructor's arguments (a copy): ``type(net)(**net.config)`` builds the same."""
        return dict(self._arguments)


class Normalizer(nn.Module):
    """Per-channel standardisation ``(x - mean) / std`` with the statistics stored as buffers.

    The statistics come from the training split (``Beat2DataModule.stats``) and travel inside every
    checkpoint, so a reloaded model normalises exactly as it did in training.
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self.register_buffer("fitted", torch.tensor(False))

    def set_stats(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        if mean.shape != self.mean.shape or std.shape != self.std.shape:
            raise ValueError(
                f"statistics of shape {tuple(mean.shape)} for a normaliser of {tuple(self.mean.shape)}"
            )
        self.mean.copy_(mean)
        self.std.copy_(std.clamp_min(1e-4))
        self.fitted.fill_(True)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean

    def to_space(self, x: torch.Tensor, mode: str) -> torch.Tensor:
        """Raw values -> the space a network works in: ``"channel"`` normalised, ``"none"`` raw
        (the official code's frames). The one definition the generator and the VAE share."""
        return self.normalize(x) if mode == "channel" else x

    def from_space(self, x: torch.Tensor, mode: str) -> torch.Tensor:
        """The inverse of :meth:`to_space`."""
        return self.denormalize(x) if mode == "channel" else x


def sinusoidal_encoding(
    positions: torch.Tensor, dim: int, max_period: float = 10_000.0
) -> torch.Tensor:
    """Transformer sinusoids: positions ``(...,)`` (frame indices or flow times) -> ``(..., dim)``."""
    half = dim // 2
    freqs = torch.exp(
        -math.log(max_period)
        * torch.arange(half, device=positions.device, dtype=torch.float32)
        / half
    )
    angles = positions.float()[..., None] * freqs
    encoding = torch.cat((torch.sin(angles), torch.cos(angles)), dim=-1)
    return nn.functional.pad(encoding, (0, dim - 2 * half))


class AdaLNBlock(nn.Module):
    """Pre-norm transformer block whose norms are modulated by a conditioning vector (DiT's adaLN-Zero).

    Self-attention over frames, cross-attention to a memory (the seed frames), then an MLP; each
    sub-layer's shift, scale and gate come from ``cond``. Gates start at zero, so every block starts
    as the identity and deep stacks train stably. ``x (B, T, D)``, ``cond (B, D)``,
    ``memory (B, M, D)`` -> ``(B, T, D)``.
    """

    def __init__(
        self, width: int, heads: int, mlp_ratio: float = 4.0, dropout: float = 0.0
    ) -> None:
        super().__init__()
        self.norms = nn.ModuleList(
            nn.LayerNorm(width, elementwise_affine=False, eps=1e-6) for _ in range(3)
        )
        self.self_attn = nn.MultiheadAttention(width, heads, dropout=dropout, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(width, heads, dropout=dropout, batch_first=True)
        hidden = int(width * mlp_ratio)
        self.mlp = nn.Sequential(
            nn.Linear(width, hidden), nn.GELU(approximate="tanh"), nn.Linear(hidden, width)
        )
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(width, 9 * width))
        nn.init.zeros_(self.modulation[-1].weight)
        nn.init.zeros_(self.modulation[-1].bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        mods = self.modulation(cond)[:, None, :].chunk(9, dim=-1)
        # addcmul: shift + norm * (1 + scale) and x + gate * y in one pass each (the same values)
        h = torch.addcmul(mods[0], self.norms[0](x), 1 + mods[1])
        x = torch.addcmul(x, mods[2], attend(self.self_attn, h, h))
        h = torch.addcmul(mods[3], self.norms[1](x), 1 + mods[4])
        x = torch.addcmul(x, mods[5], attend(self.cross_attn, h, memory))
        h = torch.addcmul(mods[6], self.norms[2](x), 1 + mods[7])
        return torch.addcmul(x, mods[8], self.mlp(h))


def attend(
    attention: nn.MultiheadAttention, query: torch.Tensor, memory: torch.Tensor
) -> torch.Tensor:
    """``attention(query, memory, memory)`` for a batch-first ``nn.MultiheadAttention`` without
    its bookkeeping: ``query (B, T, D)``, ``memory (B, M, D)`` -> ``(B, T, D)``.

    The same weights and values as the module's own forward (kept, with its parameter names, for
    the checkpoints); the module transposes batch-first inputs to sequence-first and back, and
    those copies cost about a tenth of a small generator's training step on CPU. ``memory is
    query`` takes the fused projection of self-attention.
    """
    heads, width = attention.num_heads, attention.embed_dim
    weight, bias = attention.in_proj_weight, attention.in_proj_bias

    def split_heads(t: torch.Tensor) -> torch.Tensor:  # (B, N, D) -> (B, H, N, D / H)
        return t.unflatten(-1, (heads, width // heads)).transpose(1, 2)

    if memory is query:
        q, k, v = nn.functional.linear(query, weight, bias).chunk(3, dim=-1)
    else:
        q = nn.functional.linear(query, weight[:width], bias[:width])
        k, v = nn.functional.linear(memory, weight[width:], bias[width:]).chunk(2, dim=-1)
    dropout = attention.dropout if attention.training else 0.0
    out = nn.functional.scaled_dot_product_attention(
        split_heads(q), split_heads(k), split_heads(v), dropout_p=dropout
    )
    return attention.out_proj(out.transpose(1, 2).flatten(-2))
