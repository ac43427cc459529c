"""The GlobalDiff LightningModule: flow matching over the two-stream network, the constraint losses,
the face branch, EMA, classifier-free guidance and streaming generation.

Defaults follow the official GlobalDiff code (docs/official-recipe.md lists every difference and
its switch): raw motion frames (no normalisation), the speaker id dropped for a whole batch for
guidance, the face branch's (detached) expressions fed to both streams, and, at generation, the
re-interpolating sampler with seed blending, a Savitzky-Golay filter on every window and 50/50
window joins.

It only wires pieces that live elsewhere: the network (:mod:`globaldiff.models.generator`), the face
branch (:mod:`globaldiff.models.face`), the path and samplers (:mod:`globaldiff.flow`), the losses
(:mod:`globaldiff.losses`) and the representation switch (:mod:`globaldiff.representation`).
"""

from __future__ import annotations

import contextlib
import copy
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..data.windows import MotionBatch
from ..flow import JOINS, FlowMatching, overlap_windows, savgol_smooth, stream_windows
from ..kinematics import matrix_to_rot6d, rot6d_to_matrix
from ..losses import ConstraintLosses
from ..models import FACE_MODELS, GENERATOR_NETWORKS, generator_architecture
from ..models import face_architecture as face_model_name
from ..models.blocks import Normalizer
from ..models.face import FaceTransformer
from ..models.generator import CONDITION_PARTS
from ..models.official import OfficialFaceModel, load_official_latent_encoders, official_frames
from ..representation import MOTION_DIM, ROTATION_DIM, MotionRepresentation
from ..utils.checkpoint import check_checkpoint
from .optim import adamw, configured_optimizers, upgrade_legacy, warmup_config

__all__ = [
    "COND_DROPS",
    "MOTION_NORMALIZATIONS",
    "SAMPLING_KEYS",
    "GlobalDiffModule",
    "check_vae_given",
    "orthonormalize_frames",
    "resolve_precision",
]

MOTION_NORMALIZATIONS = ("none", "channel")
# The 6D form of the frames the network reads and writes: the project's (two columns of each
# rotation) or the official scripts' (two rows), that of a checkpoint of the official script.
ROTATION_CONVENTIONS = ("columns", "rows")
# The official release's files a run can use (``official`` in conf/train.yaml).
OFFICIAL_FILE_KEYS = ("repo", "face", "masked_vae2", "masked_vae3")
# How classifier-free guidance drops the condition in training (what it drops is the network's
# ``droppable``): for a whole batch at once (the official code) or per sample.
COND_DROPS = ("batch", "sample")
# The quickstart's schedule (conf/task/generator.yaml gives the same as _partial_ configs).
DEFAULT_OPTIMIZER = adamw(2e-4)
DEFAULT_SCHEDULER = warmup_config(100)
PRECISIONS = ("32", "bf16", "auto")
# Settings that change generation but not the weights (GlobalDiffModule.load_for_sampling).
# (steps and guidance_scale are arguments of every generate call.)
SAMPLING_KEYS = ("smoothing_window", "smoothing_polyorder", "join")
FLOW_SAMPLING_KEYS = ("solver", "seed_blend")
# use_ema=false samples with the trained weights instead of their moving average.
WEIGHT_SAMPLING_KEYS = ("use_ema",)


def resolve_precision(precision: str, device: torch.device | str = "cpu") -> str:
    """``"32"`` or ``"bf16"``; ``"auto"`` is bf16 where the device has bfloat16 matrix units
    (CPUs with AVX512-BF16 or AMX, as oneDNN reports them; CUDA cards that support bf16), else 32."""
    if precision in ("32", "32-true", "fp32"):
        return "32"
    if precision in ("bf16", "bf16-true"):
        return "bf16"
    if precision != "auto":
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if torch.device(device).type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "32"
    has_units = torch.backends.cpu.get_cpu_capability() in ("AVX512", "AMX") and bool(
        torch.ops.mkldnn._is_mkldnn_bf16_supported()
    )
    return "bf16" if has_units else "32"


def check_vae_given(latent_weight: float, vae_ckpt_path: str | None) -> None:
    """L_m compares latents of a pretrained VAE: refuse to start without one."""
    if latent_weight > 0 and not vae_ckpt_path:
        raise ValueError(
            "the latent constraint L_m is on (loss.latent > 0) but no VAE was given: pretrain one "
            "with `globaldiff-train task=vae`, then pass vae_ckpt_path=<run>/checkpoints/last.ckpt "
            "(or vae_ckpt_path=official with official.repo=<a clone of the authors' repository>), "
            "or switch the term off with loss.latent=0"
        )


def reads_raw_features(face: nn.Module | None) -> bool:
    """Whether ``face`` reads raw audio features and writes raw expressions (the official face
    model, as the authors trained it) rather than the project's normalised ones."""
    return isinstance(face, OfficialFaceModel)


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")


def orthonormalize_frames(frames: torch.Tensor) -> torch.Tensor:
    """Project every 6D rotation of raw frames ``(..., 333)`` back onto a rotation (Gram-Schmidt)."""
    rot6d = frames[..., :ROTATION_DIM].unflatten(-1, (55, 6))
    clean = matrix_to_rot6d(rot6d_to_matrix(rot6d)).flatten(-2)
    return torch.cat((clean, frames[..., ROTATION_DIM:]), dim=-1)


class GlobalDiffModule(L.LightningModule):
    """Train and sample the GlobalDiff generator (and its face branch).

    Args:
        network: the flow network: the project's two-stream :class:`TwoStreamFlowNet` or the
            authors' :class:`~globaldiff.models.official.OfficialPartsNet` (built from
            ``network_config`` and ``network_architecture`` when reloading).
        face: the face branch, or ``None`` to train the body only.
        losses: the constraint losses and their weights.
        representation: ``"global"`` (the paper) or ``"local"`` (the ablation).
        vae_ckpt_path: a pretrained :class:`MotionVAEModule` checkpoint for ``L_m``; required when
            the latent loss is on.
        cond_drop_prob: probability of dropping the condition in training (for guidance).
        cond_drop: ``"batch"`` (the official code: one draw drops the condition of the whole
            batch) or ``"sample"`` (one draw per sample). What is dropped is the network's
            ``droppable`` (the speaker id alone by default).
        guidance_scale: classifier-free guidance at sampling, ``x1 = c + s (c - u)``; 0 = off.
        ema_decay: decay of the weight average used for sampling (0 = no EMA).
        face_weight: weight of the face MSE in the total loss.
        motion_normalization: ``"none"`` (the official code: the network sees raw 6D and metres)
            or ``"channel"`` (per-channel standardisation with training-split statistics).
        optimizer: a ``_partial_`` optimizer config or partial (``None``: AdamW 2e-4, no weight
            decay); scheduler: likewise for the learning-rate schedule (default: 100 warm-up steps,
            then constant; ``None``: constant). :mod:`globaldiff.lightning.optim`; checkpoints
            from before these configs (``lr``, ``weight_decay``, ``optimizer="adamw"``,
            ``warmup_steps``) load into the same configs.
        smoothing_window / smoothing_polyorder: the Savitzky-Golay filter run on every generated
            window (from frame ``seed_frames - window // 2`` on), followed by re-orthonormalising
            its rotations, before the next seed is taken; window 0 switches both off.
        join: how consecutive windows meet, ``"average"`` (50/50, official) or ``"crossfade"``.
        audio_config: the instantiable config of the audio encoder the model was trained with
            (``conf/audio``), saved so that generation from a speech file computes the same features.
        audio_normalization: ``"channel"`` (the project: audio features standardised with
            training-split statistics) or ``"none"`` (the official code: raw features, what a
            checkpoint of the official script was trained on).
        official: paths of the official release's files (``repo``, a clone of the authors'
            repository, and ``face``, ``masked_vae2``, ``masked_vae3`` where they lie elsewhere):
            ``vae_ckpt_path="official"`` takes ``L_m``'s two VAEs from them.
        face_architecture: the face model's :data:`FACE_MODELS` name (recorded, for reloading).
        rotation_convention: the 6D form of the network's frames, ``"columns"`` (the project's)
            or ``"rows"`` (the official scripts', :func:`~globaldiff.models.official.official_frames`;
            what a checkpoint of the official script reads and writes); only with raw frames.

    After training on a :class:`~globaldiff.data.Beat2DataModule`, :attr:`speaker_rest_joints`
    holds the rest joints of every training speaker (saved in the checkpoint): the speakers the
    model can be asked for, and the body each is rendered with.
    """

    def __init__(
        self,
        network: nn.Module | None = None,
        face: FaceTransformer | None = None,
        losses: ConstraintLosses | None = None,
        representation: str = "global",
        flow: FlowMatching | None = None,
        vae_ckpt_path: str | None = None,
        optimizer: Any = None,
        scheduler: Any = DEFAULT_SCHEDULER,
        cond_drop_prob: float = 0.1,
        cond_drop: str = "batch",
        guidance_scale: float = 0.0,
        ema_decay: float = 0.999,
        face_weight: float = 1.0,
        seed_frames: int = 8,
        motion_normalization: str = "none",
        smoothing_window: int = 7,
        smoothing_polyorder: int = 2,
        join: str = "average",
        network_config: dict[str, Any] | None = None,
        network_architecture: str | None = None,
        face_config: dict[str, Any] | None = None,
        loss_weights: dict[str, Any] | None = None,
        flow_config: dict[str, Any] | None = None,
        audio_config: dict[str, Any] | None = None,
        audio_normalization: str = "channel",
        official: dict[str, Any] | None = None,
        face_architecture: str | None = None,
        rotation_convention: str = "columns",
        **legacy: Any,
    ) -> None:
        super().__init__()
        optimizer, scheduler = upgrade_legacy(
            legacy, optimizer, scheduler, DEFAULT_OPTIMIZER, type(self).__name__
        )
        if network is None and "expression_dim" not in (network_config or {}):
            # A checkpoint from before the official recipe: its weights were trained on normalised
            # frames, without expressions, with all conditions dropped and the old loss terms.
            motion_normalization, cond_drop = "channel", "sample"
            network_config = {**network_config, "expression_dim": 0, "droppable": CONDITION_PARTS}
            loss_weights = {"geodesic": 0.0, "merge_anchors": False, **(loss_weights or {})}
        # Rebuild from plain configs when loaded from a checkpoint (the modules are not pickled).
        if network is None:  # a checkpoint: those before the official network name none
            network = GENERATOR_NETWORKS[network_architecture or "two_stream"](**network_config)
        network_architecture = generator_architecture(network)
        if face is None and face_config is not None:
            face = FACE_MODELS[face_architecture or "transformer"](**face_config)
        if isinstance(face, OfficialFaceModel):  # frozen, as the official training keeps it
            face.requires_grad_(False).eval()
        face_architecture = face_model_name(face) if face is not None else None
        _check_choice("audio_normalization", audio_normalization, MOTION_NORMALIZATIONS)
        _check_choice("rotation_convention", rotation_convention, ROTATION_CONVENTIONS)
        if rotation_convention == "rows" and motion_normalization != "none":
            raise ValueError(
                "rotation_convention=rows (the official scripts' 6D form) takes raw frames: "
                "motion_normalization must be none"
            )
        # plain strings: instantiate hands a dict argument over as a DictConfig
        official = {str(k): str(v) for k, v in official.items()} if official else None
        unknown_files = set(official or {}) - set(OFFICIAL_FILE_KEYS)
        if unknown_files:
            raise ValueError(
                f"unknown official files {sorted(unknown_files)}: choose among {OFFICIAL_FILE_KEYS}"
            )
        if vae_ckpt_path == "official" and representation != "global":
            raise ValueError(
                "the official VAEs (vae_ckpt_path=official) were trained on global rotations: "
                f"representation={representation} needs a VAE of its own (vae_ckpt_path=auto)"
            )
        losses = losses if losses is not None else ConstraintLosses(**(loss_weights or {}))
        flow = flow if flow is not None else FlowMatching(**(flow_config or {}))
        _check_choice("motion_normalization", motion_normalization, MOTION_NORMALIZATIONS)
        _check_choice("cond_drop", cond_drop, COND_DROPS)
        _check_choice("join", join, JOINS)
        wanted = network.config.get("expression_dim", 0)
        if wanted and (face is None or face.config["expression_dim"] != wanted):
            raise ValueError(
                f"the network takes {wanted} face expression channels per frame "
                "(model.generator.expression_dim), which the face branch predicts: give it a face "
                f"branch with expression_dim={wanted} (model.face), or set "
                "model.generator.expression_dim=0"
            )
        # What reloading needs: the networks, losses and sampler as their configs (never the
        # objects); save_hyperparameters reads these locals, every other argument as given.
        network_config, loss_weights, flow_config = network.config, losses.config, flow.config
        face_config = face.config if face is not None else None
        legacy.clear()  # upgraded into optimizer and scheduler above
        self.save_hyperparameters(ignore=["network", "face", "losses", "flow"])
        self.speaker_rest_joints: dict[int, np.ndarray] = {}
        self.network, self.face, self.losses, self.flow = network, face, losses, flow
        self.representation = MotionRepresentation(representation)
        self.motion_norm = Normalizer(MOTION_DIM)
        self.audio_norm = Normalizer(network.config["audio_dim"])
        self.expression_norm = Normalizer(100)
        self.ema = None
        if ema_decay > 0:
            self.ema = copy.deepcopy(network).requires_grad_(False)
        self.vae = None
        check_vae_given(losses.weights["latent"], vae_ckpt_path)

    @classmethod
    def from_config(cls, cfg: Any, audio_dim: int) -> GlobalDiffModule:
        """The generator of a composed training config: ``task.module`` with the networks of
        ``model.generator`` / ``model.face``, the losses of ``loss`` and the representation."""
        from hydra.utils import instantiate
        from omegaconf import OmegaConf

        check_vae_given(cfg.loss.latent, cfg.vae_ckpt_path)
        network = instantiate(cfg.model.generator, audio_dim=audio_dim)
        face = instantiate(cfg.model.face, audio_dim=audio_dim) if cfg.model.get("face") else None
        official = {
            key: str(Path(value).expanduser().resolve())
            for key, value in (cfg.get("official") or {}).items()
            if value not in (None, "")
        }
        module = instantiate(
            cfg.task.module, network=network, face=face, losses=instantiate(cfg.loss),
            representation=cfg.representation.kind, vae_ckpt_path=cfg.vae_ckpt_path,
            seed_frames=cfg.data.seed_frames, official=official or None,
        )  # fmt: skip
        # Set after instantiate, which would otherwise build the encoder from its _target_. Saved
        # in the checkpoint, so generation from a speech file computes the training features.
        module.hparams.audio_config = OmegaConf.to_container(cfg.audio, resolve=True)
        return module

    @classmethod
    def from_official_checkpoint(
        cls,
        path: str | Path,
        official: dict[str, Any] | None = None,
        state: dict[str, torch.Tensor] | None = None,
    ) -> GlobalDiffModule:
        """A checkpoint of the official training script (``epoch_<N>``: the state dict of
        ``DiffusionDITNetPartsFixedExpressions2PostNorm``) ready to sample as that script's test
        does: the network at the checkpoint's size, the released face model (``official["face"]``,
        or found beside the checkpoint or in ``official["repo"]``), raw audio features, raw frames
        in the official 6D form, no EMA, and the official sampler (the defaults). The audio
        features must be those it was trained on (1024-d WavLM-large for the released runs).

        For generation from a speech file without a seed, the seed is the rest pose (identity
        global rotations at the origin); a BEAT2 seed (``seed_npz``) is closer to the official test.
        ``state``: the file's state dict where the caller has read it already.
        """
        import os

        from ..models.official import (
            OfficialPartsNet,
            find_beside,
            load_official_face_model,
            load_official_state_dict,
            official_network_config,
            read_official_checkpoint,
        )

        official = dict(official or {})
        if state is None:
            check_checkpoint(path, "ckpt_path")
            state = read_official_checkpoint(path)
        if state is None:
            raise ValueError(
                f"{path} is not a checkpoint of the official training script (a state dict of "
                "DiffusionDITNetPartsFixedExpressions2PostNorm)"
            )
        config = official_network_config(state, heads=int(official.pop("heads", None) or 8))
        network = OfficialPartsNet(**config)
        load_official_state_dict(network, state, str(path))
        face = None
        if config["expression_dim"]:
            face_path = official.get("face") or (
                None if official.get("repo") else find_beside(path, "face")
            )
            if face_path is None and not official.get("repo"):
                raise ValueError(
                    f"{path} is an official checkpoint whose network reads the official face "
                    "model's expressions, which were not found beside it: give official.face="
                    "<SimpleSpeechModel/best.zip> or official.repo=<a clone of the official "
                    "repository>"
                )
            face = load_official_face_model(
                face_path, official.get("repo"), audio_dim=config["audio_dim"]
            )
        module = cls(
            network=network, face=face, losses=ConstraintLosses(latent=0.0), ema_decay=0.0,
            face_weight=0.0, motion_normalization="none", audio_normalization="none",
            rotation_convention="rows",
        )  # fmt: skip
        # The rest pose as the default seed: identity global rotations, the root at the origin.
        rest = torch.cat((matrix_to_rot6d(torch.eye(3)).repeat(55), torch.zeros(3)))
        module.motion_norm.set_stats(rest, torch.ones(MOTION_DIM))
        for norm in (module.audio_norm, module.expression_norm):
            norm.set_stats(torch.zeros_like(norm.mean), torch.ones_like(norm.std))
        wavlm = os.environ.get("GLOBALDIFF_WAVLM_DIR")
        if wavlm and config["audio_dim"] == 1024:
            module.hparams.audio_config = {
                "_target_": "globaldiff.data.audio.PretrainedSpeechFeatures", "model_dir": wavlm,
                "layer": None, "sample_rate": 16000, "fps": 30, "device": "cpu",
            }  # fmt: skip
        module.hparams.official_checkpoint = str(path)
        return module.eval()

    @classmethod
    def load_for_sampling(
        cls,
        path: str | Path,
        sampling: dict[str, Any] | None = None,
        official: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> GlobalDiffModule:
        """Load a checkpoint, optionally with other sampling settings than it was saved with.

        ``sampling`` keys: ``SAMPLING_KEYS`` (module settings) and ``FLOW_SAMPLING_KEYS`` (the
        flow's ``solver`` and ``seed_blend``), e.g. ``{"smoothing_window": 0}`` to generate
        without the filter, and ``use_ema`` (``False``: sample with the trained weights rather than
        their moving average); ``None`` values keep the checkpoint's. They change generation only,
        never the weights. A checkpoint of the official training script loads through
        :meth:`from_official_checkpoint` (``official``: where its released face model lies).
        """
        sampling = {k: v for k, v in (sampling or {}).items() if v is not None}
        known = SAMPLING_KEYS + FLOW_SAMPLING_KEYS + WEIGHT_SAMPLING_KEYS
        unknown = set(sampling) - set(known)
        if unknown:
            raise ValueError(
                f"unknown sampling settings {sorted(unknown)}: choose among {sorted(known)}"
            )
        use_ema = sampling.pop("use_ema", True)
        flow = {k: sampling.pop(k) for k in FLOW_SAMPLING_KEYS if k in sampling}
        check_checkpoint(path, "ckpt_path")  # one line for a truncated or foreign file
        from ..models.official import read_official_checkpoint

        # The official script saves bare state dicts (epoch_<N>); Lightning writes .ckpt files.
        state = None if Path(path).suffix == ".ckpt" else read_official_checkpoint(path)
        if state is not None:
            module = cls.from_official_checkpoint(path, official, state)
            for key in SAMPLING_KEYS:
                if key in sampling:
                    module.hparams[key] = sampling.pop(key)
        else:
            module = cls.load_from_checkpoint(path, **sampling, **kwargs)
        if flow:  # the sampler holds no weights: rebuilt over the loaded (and upgraded) settings
            module.flow = FlowMatching(**{**module.flow.config, **flow})
            module.hparams.flow_config = module.flow.config
        if not use_ema:
            module.ema = None
        return module

    # ------------------------------------------------------------------ spaces
    def to_model_space(self, motion_raw: torch.Tensor) -> torch.Tensor:
        """Raw frames -> what the network reads and predicts (raw, or per-channel normalised;
        in the official scripts' 6D form for a checkpoint of theirs)."""
        if self.hparams.rotation_convention == "rows":
            motion_raw = official_frames(motion_raw)
        return self.motion_norm.to_space(motion_raw, self.hparams.motion_normalization)

    def from_model_space(self, motion: torch.Tensor) -> torch.Tensor:
        motion = self.motion_norm.from_space(motion, self.hparams.motion_normalization)
        if self.hparams.rotation_convention == "rows":
            motion = official_frames(motion)
        return motion

    def audio_to_model_space(self, audio: torch.Tensor) -> torch.Tensor:
        """Raw audio features ``(B, T, F)`` -> what the network reads (standardised, or raw)."""
        return self.audio_norm.to_space(audio, self.hparams.audio_normalization)

    # ------------------------------------------------------------------ setup
    def _attach_vae(self, path: str) -> None:
        from .vae_module import MotionVAEModule

        if path == "official":  # the authors' two masked VAEs (docs/official-release.md)
            encoders = load_official_latent_encoders(**{
                k: v for k, v in (self.hparams.official or {}).items() if k != "face"
            })  # fmt: skip
            # Kept out of the module tree, as the project's VAE is below.
            object.__setattr__(self, "vae", encoders)
            self.losses.set_vae_encoder(encoders.latents)
            return
        if not Path(path).is_file():
            raise FileNotFoundError(f"VAE checkpoint not found: {path} (vae_ckpt_path)")
        from ..rulers import is_weights_file, load_module

        if is_weights_file(path):  # the shipped quickstart VAE (globaldiff.rulers)
            vae = load_module(MotionVAEModule, path)
        else:
            check_checkpoint(path, "vae_ckpt_path")
            vae = MotionVAEModule.load_from_checkpoint(path, map_location="cpu")
        self.attach_vae(vae, source=path)

    def attach_vae(self, vae: L.LightningModule, source: str = "the given VAE") -> None:
        """Use ``vae`` (a :class:`MotionVAEModule`) frozen, for the latent constraint ``L_m``."""
        if vae.hparams.get("representation", self.representation.kind) != self.representation.kind:
            raise ValueError(
                f"{source} was trained on {vae.hparams['representation']} rotations, this "
                f"generator uses {self.representation.kind}: pretrain a VAE with the same representation"
            )
        vae = vae.frozen()
        # Kept out of the module tree: the frozen VAE is an input, not a part of this model's
        # weights, so it is neither trained, averaged nor saved in generator checkpoints.
        object.__setattr__(self, "vae", vae)
        self.losses.set_vae_encoder(vae.latents)

    def set_statistics(self, stats: dict[str, torch.Tensor]) -> None:
        """Normalisers from training-split statistics (``Beat2DataModule.stats``)."""
        self.motion_norm.set_stats(stats["motion_mean"], stats["motion_std"])
        self.audio_norm.set_stats(stats["audio_mean"], stats["audio_std"])
        self.expression_norm.set_stats(stats["expressions_mean"], stats["expressions_std"])

    def setup(self, stage: str) -> None:
        datamodule = (
            getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        )
        if datamodule is not None and not bool(self.motion_norm.fitted):
            self.set_statistics(datamodule.stats)
        if datamodule is not None and hasattr(datamodule, "speaker_rest_joints"):
            with contextlib.suppress(RuntimeError):  # no train split in this stage
                self.speaker_rest_joints = datamodule.speaker_rest_joints("train")
        # Attached on first use, not in __init__: a checkpoint reloaded for sampling needs no VAE.
        if self.losses.needs_vae and self.vae is None:
            self._attach_vae(self.hparams.vae_ckpt_path)
        if self.vae is not None:
            self.vae.to(self.device)

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["speaker_rest_joints"] = {
            int(k): np.asarray(v).tolist() for k, v in self.speaker_rest_joints.items()
        }

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        self.speaker_rest_joints = {
            int(k): np.asarray(v, dtype=np.float32)
            for k, v in checkpoint.get("speaker_rest_joints", {}).items()
        }
        # A checkpoint from before the official sampler samples as it was evaluated then (no
        # filter, cross-faded joins, no seed blending), unless load_from_checkpoint is given
        # these settings (Lightning merges them into the saved hyperparameters).
        saved = checkpoint.get("hyper_parameters", {})
        if "smoothing_window" not in saved:
            self.hparams.smoothing_window = 0
        if "join" not in saved:
            self.hparams.join = "crossfade"
        if "seed_blend" not in (saved.get("flow_config") or {}):
            self.flow.seed_blend = self.hparams.flow_config["seed_blend"] = 0.0

    def on_fit_start(self) -> None:
        if self.vae is not None:
            self.vae.to(self.device)

    # ------------------------------------------------------------------ training
    def compute_losses(self, batch: MotionBatch, train: bool = True) -> dict[str, torch.Tensor]:
        """Every loss term of one batch, ``{"loss": total, "<term>": value}``.

        Training draws fresh flow times and noise and drops conditions for guidance; evaluation
        draws them from a generator seeded by the batch, so validation losses are comparable
        across epochs and runs.
        """
        motion = self.to_model_space(batch["motion"])
        frames = self.hparams.seed_frames
        seed = motion[:, :frames]
        audio = self.audio_to_model_space(batch["audio"])
        batch_size = motion.shape[0]
        generator = (
            None
            if train
            else torch.Generator(device=motion.device).manual_seed(int(batch["index"][0]))
        )
        t = self.flow.sample_times(batch_size, motion.device, generator)
        x0 = torch.randn(motion.shape, device=motion.device, generator=generator)
        x_t = self.flow.interpolate(x0, motion, t)
        drop = None
        if train and self.hparams.cond_drop_prob > 0:
            if self.hparams.cond_drop == "batch":
                dropped = bool(torch.rand(()) < self.hparams.cond_drop_prob)
                drop = torch.full((batch_size,), dropped, device=motion.device)
            else:
                drop = torch.rand(batch_size, device=motion.device) < self.hparams.cond_drop_prob
        face_pred = None
        raw_face = reads_raw_features(self.face)
        if self.face is not None and (self.hparams.face_weight > 0 or self.network.expression_dim):
            # The official training zeroes the speaker id for its frozen face model too when
            # guidance drops it (TrainFixedExpressions.py: pid_for_speech is the dropped pid).
            speaker = batch["speaker"]
            if raw_face and drop is not None:
                speaker = torch.where(drop, torch.zeros_like(speaker), speaker)
            face_pred = self.face(batch["audio"] if raw_face else audio, speaker)
        expressions = face_pred.detach() if self.network.expression_dim else None
        pred = self.network(x_t, t, audio, batch["speaker"], seed, drop, expressions)
        terms = dict(
            self.losses(
                pred=pred,
                target=motion,
                pred_raw=self.from_model_space(pred),
                target_raw=batch["motion"],
                seed_frames=frames,
                rest_joints=batch["rest_joints"],
                representation=self.representation,
            )
        )
        if face_pred is not None and self.hparams.face_weight > 0 and not raw_face:
            # (a frozen official face model is not trained: no face term)
            terms["face"] = F.mse_loss(
                face_pred, self.expression_norm.normalize(batch["expressions"])
            )
            terms["loss"] = terms["loss"] + self.hparams.face_weight * terms["face"]
        return terms

    def _step(self, batch: MotionBatch, stage: str) -> torch.Tensor:
        terms = self.compute_losses(batch, train=stage == "train")
        if stage == "train":
            self.loss_terms = terms  # what NonFiniteGuard checks before the backward pass
        for name, value in terms.items():
            key = f"{stage}/loss" if name == "loss" else f"{stage}/loss_{name}"
            self.log(
                key, value, prog_bar=name == "loss", batch_size=len(batch["motion"]),
                sync_dist=stage != "train",
            )  # fmt: skip
        return terms["loss"]

    def training_step(self, batch: MotionBatch, batch_idx: int) -> torch.Tensor:
        return self._step(batch, "train")

    def validation_step(self, batch: MotionBatch, batch_idx: int) -> torch.Tensor:
        return self._step(batch, "val")

    def test_step(self, batch: MotionBatch, batch_idx: int) -> torch.Tensor:
        return self._step(batch, "test")

    def on_train_batch_end(self, outputs: Any, batch: Any, batch_idx: int) -> None:
        if self.ema is None:
            return
        decay = min(self.hparams.ema_decay, (1 + self.global_step) / (10 + self.global_step))
        with torch.no_grad():
            for ema_p, p in zip(self.ema.parameters(), self.network.parameters(), strict=True):
                ema_p.lerp_(p, 1 - decay)
            for ema_b, b in zip(self.ema.buffers(), self.network.buffers(), strict=True):
                ema_b.copy_(b)

    def configure_optimizers(self):
        params = [p for p in self.parameters() if p.requires_grad]
        return configured_optimizers(
            params, self.hparams.optimizer, self.hparams.scheduler, self._trainer
        )

    # ------------------------------------------------------------------ sampling
    def sampling_network(self, precision: str = "32") -> nn.Module:
        """The EMA weights (or the raw ones without EMA), in float32 or as a cached bfloat16 copy.

        bfloat16 roughly halves CPU sampling time on processors with bf16 matrix units (AMX,
        AVX512-BF16) at about 1% relative error per network evaluation; the ODE itself is always
        integrated in float32. ``"auto"``: see :func:`resolve_precision`.
        """
        net = self.ema if self.ema is not None else self.network
        precision = resolve_precision(precision, self.device)
        if precision == "32":
            return net
        cached = self.__dict__.get("_bf16_network")
        if cached is None or cached[0] != self.global_step or cached[1] is not net:
            copy_ = copy.deepcopy(net).to(torch.bfloat16).eval()
            self.__dict__["_bf16_network"] = cached = (self.global_step, net, copy_)
        return cached[2]

    @torch.no_grad()
    def sample_window(
        self,
        audio: torch.Tensor,
        speaker: torch.Tensor,
        seed: torch.Tensor,
        generator: torch.Generator | None = None,
        steps: int | None = None,
        solver: str | None = None,
        guidance_scale: float | None = None,
        precision: str = "32",
        expressions: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """One window in the network's space: ``audio (B, W, F)`` normalised, ``seed (B, S, 333)``
        and, for a network that takes them, ``expressions (B, W, 100)`` (the face branch's output)
        -> ``(B, W, 333)``. The condition is encoded once for all solver steps, and the
        conditional and unconditional passes of guidance share one batch."""
        net = self.sampling_network(precision)
        dtype = next(net.parameters()).dtype
        scale = self.hparams.guidance_scale if guidance_scale is None else guidance_scale
        batch = audio.shape[0]
        audio, seed = audio.to(dtype), seed.to(dtype)
        if expressions is not None:
            expressions = expressions.to(dtype)
        if scale:
            drop = torch.cat(
                (torch.zeros(batch, dtype=torch.bool), torch.ones(batch, dtype=torch.bool))
            ).to(audio.device)
            condition = net.condition(
                audio.repeat(2, 1, 1), speaker.repeat(2), seed.repeat(2, 1, 1), drop,
                None if expressions is None else expressions.repeat(2, 1, 1),
            )  # fmt: skip

            def denoise(x_t, t):
                both = net.denoise(x_t.to(dtype).repeat(2, 1, 1), t.repeat(2), condition).float()
                cond, uncond = both.chunk(2)
                return cond + scale * (cond - uncond)
        else:
            condition = net.condition(audio, speaker, seed, expressions=expressions)

            def denoise(x_t, t):
                return net.denoise(x_t.to(dtype), t, condition).float()

        shape = (batch, audio.shape[1], MOTION_DIM)
        return self.flow.sample(
            denoise, shape, audio.device, generator, steps, solver, seed=seed.float()
        )

    def postprocess_window(self, window: torch.Tensor) -> torch.Tensor:
        """A generated window ``(B, W, 333)`` in the network's space, smoothed and with its
        rotations re-orthonormalised, as the official code does before taking the next seed.

        The Savitzky-Golay filter is linear with coefficients summing to 1, so filtering in the
        normalised space equals filtering raw frames; re-orthonormalisation needs raw 6D.
        """
        size = int(self.hparams.smoothing_window)
        start = max(0, self.hparams.seed_frames - size // 2)
        window = savgol_smooth(window, size, int(self.hparams.smoothing_polyorder), start)
        return self.to_model_space(orthonormalize_frames(self.from_model_space(window)))

    @torch.no_grad()
    def generate(
        self,
        audio: torch.Tensor,
        speaker: torch.Tensor,
        seed_motion: torch.Tensor | None = None,
        window: int = 60,
        seed: int = 0,
        steps: int | None = None,
        solver: str | None = None,
        guidance_scale: float | None = None,
        precision: str = "32",
        progress: bool = False,
    ) -> dict[str, torch.Tensor]:
        """Stream any length: raw ``audio (B, T, F)`` features, ``speaker (B,)``, raw
        ``seed_motion (B, S, 333)`` (default: the training mean pose) -> ``motion (B, T, 333)`` raw
        frames with re-orthonormalised rotations, the same as BEAT2 ``poses (B, T, 165)`` (local
        axis-angle) and ``trans (B, T, 3)``, and ``expressions (B, T, 100)``. Deterministic for
        ``seed``. ``precision="bf16"`` samples with a bfloat16 copy of the network (see
        :meth:`sampling_network`); ``"auto"`` picks it where the hardware has bf16 units."""
        was_training = self.training
        self.eval()
        frames = self.hparams.seed_frames
        audio_n = self.audio_to_model_space(audio)
        if seed_motion is None:
            seed_motion = self.motion_norm.mean.expand(audio.shape[0], frames, MOTION_DIM)
        seed_m = self.to_model_space(seed_motion)
        generator = torch.Generator(device=audio.device).manual_seed(seed)
        face = None
        raw_face = reads_raw_features(self.face)
        if self.face is not None:
            face = overlap_windows(
                lambda a: self.face(a, speaker), audio if raw_face else audio_n, window, frames
            )
        takes_expressions = bool(self.network.expression_dim)
        inputs = torch.cat((audio_n, face), dim=-1) if takes_expressions else audio_n
        audio_dim = audio_n.shape[-1]

        def window_fn(input_window, seed_window):
            return self.sample_window(
                input_window[..., :audio_dim], speaker, seed_window, generator, steps, solver,
                guidance_scale, precision,
                input_window[..., audio_dim:] if takes_expressions else None,
            )  # fmt: skip

        motion_m = stream_windows(
            window_fn, inputs, seed_m, window, frames, progress,
            join=self.hparams.join,
            # without the filter, windows are kept as sampled (the project's former behaviour)
            postprocess=self.postprocess_window if self.hparams.smoothing_window else None,
        )  # fmt: skip
        motion = orthonormalize_frames(self.from_model_space(motion_m))
        poses, translation = self.representation.to_axis_angle(motion)
        out = {"motion": motion, "poses": poses, "trans": translation}
        if face is not None:
            out["expressions"] = face if raw_face else self.expression_norm.denormalize(face)
        self.train(was_training)
        return out
