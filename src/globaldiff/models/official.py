"""The authors' generator network, ported: ``DiffusionDITNetPartsFixedExpressions2PostNorm``.

The network that ``Scripts/FM/TrainFixedExpressions.py`` of the official repository (github
Xiangyue-Zhang/GlobalDiff, ``Scripts/FM/Net.py``) trains, written here from its reference and
checked against it (``tests/models/test_official.py``, on a fixture that the reference produced
outside the project). Its parameter names are the reference's, so a state dict that the official
script saved loads as it is (:func:`load_official_state_dict`).

How it differs from the project's :class:`~globaldiff.models.generator.TwoStreamFlowNet`
(docs/official-recipe.md, row 13):

- two streams, hands (joints 25-54) and body (the official order: upper body
  ``3, 6, 9, 12-21``, lower body ``0, 1, 2, 4, 5, 7, 8, 10, 11`` and the root translation, then
  the face joints ``22-24``), each reading its own part, the whole noisy frame with the face
  expressions, and the audio, fused by one linear layer;
- post-norm adaLN blocks with gates: ``x = LN(x + g * Attn(x * (1 + s) + b))``, then the same
  with a 2x GELU feed-forward; before them, the first ``seed_frames`` tokens (and only those)
  cross-attend, ungated, to the seed frames, which a gated, modulated feed-forward refines;
- the flow time enters as ``Linear(1 -> width)`` on the raw ``t`` (no sinusoids), concatenated
  with a 64-d speaker MLP of the one-hot id; speaker 0 is the null id of classifier-free guidance
  (what the official script trains with the pid zeroed);
- interleaved sin/cos positional encodings (``positional_encodings``' ``PositionalEncoding1D``)
  added to the stream tokens and to the seed tokens;
- no final norm: a linear layer per stream writes its part back into the 333 channels.

Paper size (width 384, 6 blocks per stream, 8 heads, 1024-d audio) has 43.1M parameters, the
reference's count (the project's network: 46.4M).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ..kinematics import rot6d_transpose
from ..representation import MOTION_DIM, ROTATION_DIM
from .blocks import RecordsArguments, attend
from .generator import FlowNetwork

__all__ = [
    "BODY_CHANNELS",
    "HAND_CHANNELS",
    "RELEASED_FILES",
    "OfficialCondition",
    "OfficialFaceModel",
    "OfficialLatentEncoders",
    "OfficialPartsNet",
    "OfficialVAEEncoder",
    "find_beside",
    "load_official_face_model",
    "load_official_latent_encoders",
    "load_official_state_dict",
    "load_official_vae_encoder",
    "official_frames",
    "official_network_config",
    "read_official_checkpoint",
    "released_file",
]

# The trained files of the official release, by where a clone of its repository holds them.
RELEASED_FILES = {
    "face": "Scripts/FM/ckpt/split/SimpleSpeechModel/best.zip",
    "masked_vae2": "Scripts/VAE/ckpt/split/global/MaskedVAE2-HorizonFlip/best.pt",
    "masked_vae3": "Scripts/VAE/ckpt/split/global/MaskedVAE3-HorizonFlip/best.pt",
}


def released_file(
    name: str, path: str | Path | None = None, repo: str | Path | None = None
) -> Path:
    """The released file ``name`` (a key of :data:`RELEASED_FILES`): ``path`` where given, else
    its place in ``repo``, a clone of the official repository (``official.repo``). One clear error
    where neither is given or the file is absent (a snapshot or a clone without Git LFS may list
    a file it does not hold)."""
    if name not in RELEASED_FILES:
        raise KeyError(f"unknown released file {name!r}: one of {sorted(RELEASED_FILES)}")
    where = RELEASED_FILES[name]
    if path in (None, ""):
        if repo in (None, ""):
            raise ValueError(
                f"the official {name} file is needed but neither official.repo=<a clone of "
                f"github Xiangyue-Zhang/GlobalDiff> nor official.{name}=<path to {Path(where).name}> "
                "is set (docs/official-release.md)"
            )
        path = Path(repo) / where
    path = Path(path).expanduser()
    if not path.is_file():
        raise FileNotFoundError(
            f"official {name} file not found: {path} (in a clone of the official repository it is "
            f"{where}; set official.repo or official.{name})"
        )
    return path


STYLE_DIM = 64  # the official speaker embedding's width


def _rot6d_channels(joints: list[int]) -> list[int]:
    return [6 * j + k for j in joints for k in range(6)]


# The official part order (SMPLXConfig.GetBodyPartIndices of the reference, rot6d): what each
# stream reads and writes, in the order its input and output layers expect.
HAND_CHANNELS = _rot6d_channels(list(range(25, 55)))
BODY_CHANNELS = (
    _rot6d_channels([3, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21])  # upper
    + _rot6d_channels([0, 1, 2, 4, 5, 7, 8, 10, 11])  # lower
    + [330, 331, 332]  # root translation (the official lower part's tail)
    + _rot6d_channels([22, 23, 24])  # face joints: jaw, eyes
)


def official_frames(frames: torch.Tensor) -> torch.Tensor:
    """Frames ``(..., 333)`` in the project's 6D form (two columns of each global rotation) <->
    the official scripts' (two rows: ``Util.matrix_to_rotation_6d``), the translation as it is;
    an involution on rotations (:func:`~globaldiff.kinematics.rot6d_transpose`). What the
    official network, VAEs and checkpoints read and write."""
    rotations = rot6d_transpose(frames[..., :ROTATION_DIM].unflatten(-1, (-1, 6))).flatten(-2)
    return torch.cat((rotations, frames[..., ROTATION_DIM:]), dim=-1)


def interleaved_positions(frames: int, width: int, device=None) -> torch.Tensor:
    """``PositionalEncoding1D(width)`` of ``positional_encodings``: ``(frames, width)`` with sin and
    cos interleaved, frequencies ``10000^(-2i / width)``."""
    channels = 2 * ((width + 1) // 2)
    inv_freq = 1.0 / (10000 ** (torch.arange(0, channels, 2, device=device).float() / channels))
    angles = torch.arange(frames, device=device, dtype=torch.float32)[:, None] * inv_freq
    return torch.stack((angles.sin(), angles.cos()), dim=-1).flatten(-2)[:, :width]


class _StyleEmbedding(nn.Module):
    def __init__(self, num_speakers: int, dim: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(num_speakers, dim * 2), nn.SiLU(), nn.Linear(dim * 2, dim)
        )

    def forward(self, one_hot: torch.Tensor) -> torch.Tensor:
        return self.mlp(one_hot)


class PostNormSeedBlock(nn.Module):
    """``DiTBlock2PostNorm``: seed cross-attention on the first ``seed_frames`` tokens, then
    post-norm, gated adaLN self-attention and feed-forward. ``x (B, T, D)``, ``seed (B, S, D)``,
    ``cond (B, D)`` -> ``(B, T, D)``."""

    def __init__(self, width: int, heads: int, seed_frames: int, dropout: float = 0.0) -> None:
        super().__init__()
        self.ln1 = nn.LayerNorm(width, elementwise_affine=False)
        self.ln2 = nn.LayerNorm(width, elementwise_affine=False)
        self.mlp = nn.Sequential(nn.SiLU(), nn.Linear(width, width * 9))
        self.attn = nn.MultiheadAttention(width, heads, dropout=dropout, batch_first=True)
        self.ff = nn.Sequential(nn.Linear(width, width * 2), nn.GELU(), nn.Linear(width * 2, width))
        nn.init.zeros_(self.mlp[-1].weight)  # adaLN-Zero: every gate starts closed
        nn.init.zeros_(self.mlp[-1].bias)
        self.ln_seed_poses = nn.LayerNorm(width, elementwise_affine=False)
        self.ff_seed_poses = nn.Sequential(
            nn.Linear(width, width), nn.GELU(), nn.Linear(width, width)
        )
        self.cross_attn = nn.MultiheadAttention(width, heads, dropout=dropout, batch_first=True)
        self.seed_frames = seed_frames

    def forward(self, x: torch.Tensor, seed: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        modulation = self.mlp(cond)[:, None].chunk(9, dim=-1)
        gate1, scale1, shift1, gate2, scale2, shift2, gate3, scale3, shift3 = modulation
        seed = seed + gate3 * self.ff_seed_poses(
            torch.addcmul(shift3, self.ln_seed_poses(seed), 1 + scale3)
        )
        head = x[:, : self.seed_frames]
        x = torch.cat((head + attend(self.cross_attn, head, seed), x[:, self.seed_frames :]), dim=1)
        h = torch.addcmul(shift1, x, 1 + scale1)
        x = self.ln1(x + gate1 * attend(self.attn, h, h))
        h = torch.addcmul(shift2, x, 1 + scale2)
        return self.ln2(x + gate2 * self.ff(h))


@dataclass
class OfficialCondition:
    """What stays fixed across the solver steps of one window."""

    audio: torch.Tensor  # (B, T, D) projected audio
    style: torch.Tensor  # (B, 64) speaker embedding (the null id's where dropped)
    seed_hand: torch.Tensor  # (B, S, D) projected hand seed + positions
    seed_body: torch.Tensor  # (B, S, D)
    expressions: torch.Tensor | None  # (B, T, E)


class OfficialPartsNet(RecordsArguments, FlowNetwork):
    REFERENCE = "DiffusionDITNetPartsFixedExpressions2PostNorm"

    """``x1_hat = f(x_t, t, audio, speaker, seed, expressions)`` as the official network computes
    it; the same interface as :class:`~globaldiff.models.generator.TwoStreamFlowNet` (``condition``
    once per window, ``denoise`` per solver step), on frames ``(B, T, 333)``.

    Args:
        audio_dim: audio feature channels (1024: WavLM/HuBERT-large, the official input).
        num_speakers: one-hot size (31: BEAT2 ids 1-30; 0 is the null id of guidance).
        width, depth, heads: per stream (official: 384, 6, 8).
        seed_frames: the seed frames and the tokens that attend to them (8).
        expression_dim: face expression channels concatenated to the noisy frame (100; 0: none).
        droppable: what guidance drops; the official network can drop the speaker alone.
        dropout: attention dropout (0, the official; ``nn.MultiheadAttention``'s default).
    """

    def __init__(
        self,
        audio_dim: int = 1024,
        num_speakers: int = 31,
        width: int = 384,
        depth: int = 6,
        heads: int = 8,
        seed_frames: int = 8,
        expression_dim: int = 100,
        droppable: tuple[str, ...] | list[str] = ("speaker",),
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if tuple(droppable) != ("speaker",):
            raise ValueError(
                "the official network drops the speaker alone for guidance (its null id 0): "
                f"droppable must be [speaker], got {list(droppable)}"
            )
        if width <= STYLE_DIM:
            raise ValueError(f"width must exceed the {STYLE_DIM}-d speaker embedding, got {width}")
        self.width, self.num_speakers, self.seed_frames = width, num_speakers, seed_frames
        self.expression_dim, self.droppable = expression_dim, tuple(droppable)
        frame_dim = MOTION_DIM + expression_dim
        self.in_hand = nn.Linear(len(HAND_CHANNELS), width)
        self.in_body = nn.Linear(len(BODY_CHANNELS), width)
        self.in_x_hand = nn.Linear(frame_dim, width)
        self.in_x_body = nn.Linear(frame_dim, width)
        self.hand_fuse = nn.Linear(width * 3, width)
        self.body_fuse = nn.Linear(width * 3, width)
        self.transformer_hand = nn.ModuleList(
            PostNormSeedBlock(width, heads, seed_frames, dropout) for _ in range(depth)
        )
        self.transformer_body = nn.ModuleList(
            PostNormSeedBlock(width, heads, seed_frames, dropout) for _ in range(depth)
        )
        self.hand = nn.Linear(width, len(HAND_CHANNELS))
        self.body = nn.Linear(width, len(BODY_CHANNELS))
        self.time_embed = nn.Sequential(
            nn.Linear(1, width), nn.SiLU(), nn.Linear(width, width - STYLE_DIM)
        )
        self.style_embed = _StyleEmbedding(num_speakers, STYLE_DIM)
        self.seed_prj_hand = nn.Linear(len(HAND_CHANNELS), width)
        self.seed_prj_body = nn.Linear(len(BODY_CHANNELS), width)
        self.hubert_prj = nn.Sequential(
            nn.Linear(audio_dim, width), nn.SiLU(), nn.Linear(width, width)
        )
        self.register_buffer("hand_channels", torch.tensor(HAND_CHANNELS), persistent=False)
        self.register_buffer("body_channels", torch.tensor(BODY_CHANNELS), persistent=False)

    def describe(self) -> str:
        return f"width {self.width}, {len(self.transformer_hand)} blocks per stream"

    def condition(
        self,
        audio: torch.Tensor,
        speaker: torch.Tensor,
        seed: torch.Tensor,
        drop: torch.Tensor | None = None,
        expressions: torch.Tensor | None = None,
    ) -> OfficialCondition:
        """``audio (B, T, F)``, ``speaker (B,)``, ``seed (B, S, 333)``, ``expressions (B, T, E)``;
        ``drop (B,)`` bool: those samples get the null speaker id 0."""
        self.check_expressions(expressions)
        if seed.shape[1] < self.seed_frames:
            raise ValueError(
                f"the network needs {self.seed_frames} seed frames, got {seed.shape[1]}"
            )
        if drop is not None:
            speaker = torch.where(drop, torch.zeros_like(speaker), speaker)
        dtype = audio.dtype
        style = self.style_embed(F.one_hot(speaker, num_classes=self.num_speakers).to(dtype))
        seed = seed[:, : self.seed_frames]
        positions = interleaved_positions(self.seed_frames, self.width, seed.device).to(dtype)
        return OfficialCondition(
            audio=self.hubert_prj(audio),
            style=style,
            seed_hand=self.seed_prj_hand(seed[..., self.hand_channels]) + positions,
            seed_body=self.seed_prj_body(seed[..., self.body_channels]) + positions,
            expressions=expressions.to(dtype) if self.expression_dim else None,
        )

    def denoise(
        self, x_t: torch.Tensor, t: torch.Tensor, condition: OfficialCondition
    ) -> torch.Tensor:
        """``x_t (B, T, 333)``, ``t (B,)`` in [0, 1] -> ``x1_hat (B, T, 333)``."""
        frame = x_t
        if condition.expressions is not None:
            frame = torch.cat((x_t, condition.expressions), dim=-1)
        positions = interleaved_positions(x_t.shape[1], self.width, x_t.device).to(x_t.dtype)
        hand = self.hand_fuse(
            torch.cat((self.in_hand(x_t[..., self.hand_channels]), self.in_x_hand(frame),
                       condition.audio), dim=-1)
        ) + positions  # fmt: skip
        body = self.body_fuse(
            torch.cat((self.in_body(x_t[..., self.body_channels]), self.in_x_body(frame),
                       condition.audio), dim=-1)
        ) + positions  # fmt: skip
        cond = torch.cat((self.time_embed(t.reshape(-1, 1).to(x_t.dtype)), condition.style), dim=-1)
        for block in self.transformer_hand:
            hand = block(hand, condition.seed_hand, cond)
        for block in self.transformer_body:
            body = block(body, condition.seed_body, cond)
        out = x_t.new_zeros(x_t.shape)
        out[..., self.hand_channels] = self.hand(hand)
        out[..., self.body_channels] = self.body(body)
        return out


# Buffers of the reference that the ports compute instead (PositionalEncoding1D's frequencies).
_REFERENCE_ONLY_SUFFIX = "penc.inv_freq"


def load_official_state_dict(net: nn.Module, state_dict: dict[str, Any], source: str) -> None:
    """Load a state dict of an official network (as ``torch.save(net.state_dict())`` or a DDP
    ``module.``-prefixed one wrote it) into its port ``net``; raise ``ValueError`` naming
    ``source``, the architecture and the first mismatched tensors when it does not fit. Nothing is
    half-loaded: the names and shapes are checked before any tensor is copied. The parts of the
    file that the port leaves out on purpose (``net.UNUSED_PREFIXES``: a VAE's decoder) are
    skipped."""
    skipped = tuple(getattr(net, "UNUSED_PREFIXES", ()))
    state = {k.removeprefix("module."): v for k, v in state_dict.items()}
    state = {
        k: v
        for k, v in state.items()
        if not k.endswith(_REFERENCE_ONLY_SUFFIX) and not (skipped and k.startswith(skipped))
    }
    own = net.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    wrong = [
        f"{k}: {tuple(state[k].shape)} in the file, {tuple(own[k].shape)} expected"
        for k in own
        if k in state and tuple(state[k].shape) != tuple(own[k].shape)
    ]
    if missing or unexpected or wrong:
        parts = []
        if wrong:
            parts.append("; ".join(wrong[:3]))
        if missing:
            parts.append(f"missing {', '.join(missing[:3])}" + (" ..." if len(missing) > 3 else ""))
        if unexpected:
            parts.append(
                f"unexpected {', '.join(unexpected[:3])}" + (" ..." if len(unexpected) > 3 else "")
            )
        raise ValueError(
            f"{source} does not fit the official {net.REFERENCE} ({net.describe()}): "
            + ". ".join(parts)
        )
    net.load_state_dict(state)


class OfficialFaceModel(RecordsArguments, nn.Module):
    """The authors' face model, ``SimpleSpeechModel`` (``Scripts/FM/Net.py``): 100 FLAME expression
    coefficients per frame from the audio features and the speaker, frozen in their training of
    the generator (``TrainFixedExpressions.py``), whose streams read its expressions.

    The audio features and a 64-d speaker MLP (of the one-hot id) are mapped to ``width``, given
    interleaved positions and run through a pre-norm ``nn.TransformerDecoder`` (``depth`` layers,
    ``heads`` heads, feed-forward 2x, ReLU) that attends to its own input as memory; a linear layer
    (zero at init) gives the expressions. ``audio (B, T, F)``, ``speaker (B,)`` -> ``(B, T, 100)``.
    """

    REFERENCE = "SimpleSpeechModel"

    def __init__(
        self,
        audio_dim: int = 1024,
        num_speakers: int = 31,
        width: int = 512,
        depth: int = 4,
        heads: int = 4,
        expression_dim: int = 100,
        dropout: float = 0.1,
    ) -> None:
        super().__init__()
        self.num_speakers, self.width = num_speakers, width
        layer = nn.TransformerDecoderLayer(
            d_model=width, nhead=heads, dim_feedforward=2 * width, dropout=dropout,
            batch_first=True, norm_first=True,
        )  # fmt: skip
        self.transformer_decoder = nn.TransformerDecoder(layer, num_layers=depth)
        self.audio_feature_map = nn.Linear(audio_dim + STYLE_DIM, width)
        self.vertice_map_r = nn.Linear(width, expression_dim)
        nn.init.zeros_(self.vertice_map_r.weight)
        nn.init.zeros_(self.vertice_map_r.bias)
        self.style_embed = _StyleEmbedding(num_speakers, STYLE_DIM)

    def describe(self) -> str:
        return f"width {self.width}, {len(self.transformer_decoder.layers)} decoder layers"

    def train(self, mode: bool = True) -> OfficialFaceModel:
        # Frozen in eval mode (no dropout), as TrainFixedExpressions.py keeps it, also inside a
        # module that is put in training mode.
        return super().train(False)

    def forward(self, audio: torch.Tensor, speaker: torch.Tensor) -> torch.Tensor:
        one_hot = F.one_hot(speaker, num_classes=self.num_speakers).to(audio.dtype)
        style = self.style_embed(one_hot)[:, None].expand(-1, audio.shape[1], -1)
        h = self.audio_feature_map(torch.cat((audio, style), dim=-1))
        h = h + interleaved_positions(h.shape[1], self.width, h.device).to(h.dtype)
        return self.vertice_map_r(self.transformer_decoder(h, h))


def _read_released_state(path: str | Path, what: str, where: str) -> dict[str, Any]:
    """The state dict in a released ``.pt`` file, or in the one ``.pt`` of a released ``.zip``
    (``best.zip`` holding ``best.pt``); one clear error for a missing or unreadable file."""
    import io
    import zipfile

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path} ({where} of the official repository)")
    source: Any = path
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            members = [n for n in names if n.endswith(".pt")]
            if len(members) == 1 and not any(n.endswith("data.pkl") for n in names):
                source = io.BytesIO(archive.read(members[0]))  # best.zip holding best.pt
    try:
        state = torch.load(source, map_location="cpu", weights_only=True)
    except Exception as error:
        raise ValueError(f"cannot read {path} as the {what}'s state dict: {error}") from error
    if not isinstance(state, dict):
        raise ValueError(f"{path} holds a {type(state).__name__}, not a state dict")
    return state


def load_official_face_model(
    path: str | Path | None = None, repo: str | Path | None = None, **config: Any
) -> OfficialFaceModel:
    """The frozen face model of the official release, from its ``best.pt`` or the ``best.zip``
    that holds it (``path``, or its place in ``repo``, a clone of the official repository), in
    eval mode. ``config``: other constructor settings than the official ones. One clear error for
    a missing, unreadable or mismatched file, and for audio features of another width than the
    file was trained on."""
    path = released_file("face", path, repo)
    state = _read_released_state(
        path, "official face model", "Scripts/FM/ckpt/split/SimpleSpeechModel/best.zip, or the "
        "best.pt inside it",
    )  # fmt: skip
    feature_map = state.get(
        "audio_feature_map.weight", state.get("module.audio_feature_map.weight")
    )
    audio_dim = config.get("audio_dim", 1024)
    if feature_map is not None and feature_map.shape[-1] - STYLE_DIM != audio_dim:
        raise ValueError(
            f"{path} was trained on {feature_map.shape[-1] - STYLE_DIM}-d audio features "
            f"(WavLM-large: audio=wavlm with audio.model_dir=<local folder>), this run's have "
            f"{audio_dim}: choose the audio it was trained on, or the project's face branch"
        )
    model = OfficialFaceModel(**config)
    load_official_state_dict(model, state, str(path))
    return model.requires_grad_(False).eval()


def load_official_vae_encoder(path: str | Path, pools: int, **config: Any) -> OfficialVAEEncoder:
    """The frozen encoder of one of the official masked VAEs from its ``best.pt``
    (``Scripts/VAE/ckpt/split/global/MaskedVAE2-HorizonFlip/`` with ``pools=1``,
    ``MaskedVAE3-HorizonFlip/`` with ``pools=2``), in eval mode."""
    name = "MaskedVAE2" if pools == 1 else "MaskedVAE3"
    state = _read_released_state(
        path, f"official {name}", f"Scripts/VAE/ckpt/split/global/{name}-HorizonFlip/best.pt"
    )
    model = OfficialVAEEncoder(pools=pools, **config)
    load_official_state_dict(model, state, str(path))
    return model.requires_grad_(False).eval()


class _ResBlock1D(nn.Module):
    """``BasicBlocks.ResBlock1D`` of the reference: BN-SiLU-conv twice, plus the input."""

    def __init__(self, channels: int, kernel_size: int = 3) -> None:
        super().__init__()
        self.bn1 = nn.BatchNorm1d(channels)
        self.bn2 = nn.BatchNorm1d(channels)
        self.conv1 = nn.Conv1d(channels, channels, kernel_size, padding=kernel_size // 2)
        self.conv2 = nn.Conv1d(channels, channels, kernel_size, padding=kernel_size // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, C, T)
        h = self.conv1(F.silu(self.bn1(x)))
        return x + self.conv2(F.silu(self.bn2(h)))


class _VAEEncoderBody(nn.Module):
    def __init__(self, width: int, latent_dim: int, pools: int, depth: int, heads: int) -> None:
        super().__init__()
        self.in_prj = nn.Linear(width, width)
        blocks: list[nn.Module] = []
        per_pool = 3 if pools == 1 else 2  # MaskedVAE2: 3 blocks then a pool; MaskedVAE3: 2, 2
        for _ in range(pools):
            blocks += [_ResBlock1D(width) for _ in range(per_pool)]
            blocks.append(nn.MaxPool1d(2, stride=2))
        self.resnets = nn.Sequential(*blocks)
        layer = nn.TransformerEncoderLayer(
            width, heads, width * 4, batch_first=True, norm_first=False
        )
        self.encoders = nn.TransformerEncoder(layer, num_layers=depth, enable_nested_tensor=False)
        self.out_prj = nn.Linear(width, 2 * latent_dim)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        h = self.resnets(self.in_prj(h).transpose(1, 2)).transpose(1, 2)
        h = h + interleaved_positions(h.shape[1], h.shape[-1], h.device).to(h.dtype)
        return self.out_prj(self.encoders(h))


class OfficialVAEEncoder(RecordsArguments, nn.Module):
    """The encoder of one of the authors' two masked VAEs behind ``L_m`` (``Scripts/VAE/VAE.py``):
    ``MaskedVAE2`` (``pools=1``: latents at half the frame rate) or ``MaskedVAE3`` (``pools=2``: a
    quarter), as ``TrainFixedExpressions.py`` uses them: ``encode`` of raw frames, the means.

    ``in_prj`` (333 -> 256), then ``E``: a linear layer, residual 1-D conv blocks with max-pooling,
    interleaved positions, a post-norm ``nn.TransformerEncoder`` (6 layers, 8 heads, feed-forward
    4x) and a linear layer to the mean and log-variance (128 each). The decoder ``D`` and the
    mask token of the released file are not needed for ``L_m`` and are skipped on loading.
    ``frames (B, T, 333)`` -> ``mean, logvar (B, T / 2**pools, 128)``.
    """

    UNUSED_PREFIXES = ("D.", "mask_val")

    def __init__(
        self,
        pools: int = 1,
        in_channels: int = MOTION_DIM,
        width: int = 256,
        latent_dim: int = 128,
        depth: int = 6,
        heads: int = 8,
    ) -> None:
        super().__init__()
        if pools not in (1, 2):
            raise ValueError(f"pools must be 1 (MaskedVAE2) or 2 (MaskedVAE3), got {pools}")
        self.pools = pools
        self.REFERENCE = "MaskedVAE2" if pools == 1 else "MaskedVAE3"
        self.in_prj = nn.Linear(in_channels, width)
        self.E = _VAEEncoderBody(width, latent_dim, pools, depth, heads)

    def describe(self) -> str:
        return f"its encoder, {2**self.pools}x down-sampling"

    def forward(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, logvar = self.E(self.in_prj(frames)).chunk(2, dim=-1)
        return mean, logvar


class OfficialLatentEncoders(nn.Module):
    """``L_m``'s two frozen encoders as ``TrainFixedExpressions.py`` uses them: the means of
    MaskedVAE2 (half the frame rate) and MaskedVAE3 (a quarter) of raw frames. ``latents(frames
    (B, T, 333))`` -> ``[(B, T / 2, 128), (B, T / 4, 128)]``, what
    :class:`~globaldiff.losses.LatentLoss` compares (0.2 x smooth-L1 per scale, summed)."""

    def __init__(self, masked_vae2: OfficialVAEEncoder, masked_vae3: OfficialVAEEncoder) -> None:
        super().__init__()
        self.masked_vae2, self.masked_vae3 = masked_vae2, masked_vae3

    def train(self, mode: bool = True) -> OfficialLatentEncoders:
        return super().train(False)  # frozen: batch norms keep their released statistics

    def latents(self, frames: torch.Tensor) -> list[torch.Tensor]:
        """Raw frames ``(B, T, 333)`` in the project's 6D form; the VAEs were trained on the
        official (rows') form, which they are given."""
        frames = official_frames(frames)
        return [self.masked_vae2(frames)[0], self.masked_vae3(frames)[0]]


def load_official_latent_encoders(
    masked_vae2: str | Path | None = None,
    masked_vae3: str | Path | None = None,
    repo: str | Path | None = None,
) -> OfficialLatentEncoders:
    """The two released VAEs' encoders, frozen, from their ``best.pt`` (given, or found in
    ``repo``, a clone of the official repository)."""
    return OfficialLatentEncoders(
        load_official_vae_encoder(released_file("masked_vae2", masked_vae2, repo), pools=1),
        load_official_vae_encoder(released_file("masked_vae3", masked_vae3, repo), pools=2),
    ).requires_grad_(False)


def _strip_ddp(state: dict[str, Any]) -> dict[str, Any]:
    return {k.removeprefix("module."): v for k, v in state.items()}


def read_official_checkpoint(path: str | Path) -> dict[str, torch.Tensor] | None:
    """The state dict in ``path`` if it is a checkpoint of the official training script (its
    ``torch.save(net.module.state_dict())``, named ``epoch_<N>``), else ``None`` (a Lightning
    checkpoint, or anything else)."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception:
        return None  # not a plain state dict (a Lightning checkpoint holds more than tensors)
    if not isinstance(state, dict) or "state_dict" in state:
        return None
    state = _strip_ddp(state)
    if "in_hand.weight" not in state or "transformer_hand.0.mlp.1.weight" not in state:
        return None
    return state


def official_network_config(state: dict[str, torch.Tensor], heads: int = 8) -> dict[str, Any]:
    """The :class:`OfficialPartsNet` arguments of an official state dict: width, depth, audio,
    speaker and expression channels from its tensors' shapes. The heads leave no trace in the
    weights: the official 8 unless given."""
    state = _strip_ddp(state)
    depth = 1 + max(int(k.split(".")[1]) for k in state if k.startswith("transformer_hand."))
    return {
        "audio_dim": int(state["hubert_prj.0.weight"].shape[1]),
        "num_speakers": int(state["style_embed.mlp.0.weight"].shape[1]),
        "width": int(state["in_hand.weight"].shape[0]),
        "depth": depth,
        "heads": heads,
        "expression_dim": int(state["in_x_hand.weight"].shape[1]) - MOTION_DIM,
    }


def find_beside(checkpoint: str | Path, name: str) -> Path | None:
    """A released file next to an official checkpoint: the official script writes
    ``Scripts/FM/ckpt/split/<run>/epoch_<N>``, beside ``ckpt/split/SimpleSpeechModel/``; or in
    the clone that holds the checkpoint's folder."""
    checkpoint = Path(checkpoint).resolve()
    where = Path(RELEASED_FILES[name])
    candidates = []
    if name == "face":
        for folder in (checkpoint.parent.parent / where.parent.name, checkpoint.parent):
            candidates += [folder / "best.zip", folder / "best.pt"]
    for parent in checkpoint.parents:  # the root of a clone: the folder holding Scripts/
        if (parent / "Scripts").is_dir():
            candidates.append(parent / where)
            break
    return next((c for c in candidates if c.is_file()), None)
