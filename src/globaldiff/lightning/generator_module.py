"""The GlobalDiff LightningModule: flow matching over the two-stream network, the constraint losses,
the face branch, EMA, classifier-free guidance and streaming generation.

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
from ..flow import FlowMatching, overlap_windows, stream_windows
from ..kinematics import matrix_to_rot6d, rot6d_to_matrix
from ..losses import ConstraintLosses
from ..models.blocks import Normalizer
from ..models.face import FaceTransformer
from ..models.generator import TwoStreamFlowNet
from ..representation import MOTION_DIM, ROTATION_DIM, MotionRepresentation

__all__ = ["GlobalDiffModule", "check_vae_given", "orthonormalize_frames"]


def check_vae_given(latent_weight: float, vae_ckpt_path: str | None) -> None:
    """L_m compares latents of a pretrained VAE: refuse to start without one."""
    if latent_weight > 0 and not vae_ckpt_path:
        raise ValueError(
            "the latent constraint L_m is on (loss.latent > 0) but no VAE was given: pretrain one "
            "with `globaldiff-train task=vae`, then pass vae_ckpt_path=<run>/checkpoints/last.ckpt, "
            "or switch the term off with loss.latent=0"
        )


def orthonormalize_frames(frames: torch.Tensor) -> torch.Tensor:
    """Project every 6D rotation of raw frames ``(..., 333)`` back onto a rotation (Gram-Schmidt)."""
    rot6d = frames[..., :ROTATION_DIM].unflatten(-1, (55, 6))
    clean = matrix_to_rot6d(rot6d_to_matrix(rot6d)).flatten(-2)
    return torch.cat((clean, frames[..., ROTATION_DIM:]), dim=-1)


class GlobalDiffModule(L.LightningModule):
    """Train and sample the GlobalDiff generator (and its face branch).

    Args:
        network: the two-stream flow network (built from ``network_config`` when reloading).
        face: the face branch, or ``None`` to train the body only.
        losses: the constraint losses and their weights.
        representation: ``"global"`` (the paper) or ``"local"`` (the ablation).
        vae_ckpt_path: a pretrained :class:`MotionVAEModule` checkpoint for ``L_m``; required when
            the latent loss is on.
        cond_drop_prob: share of training samples whose condition is dropped (for guidance).
        guidance_scale: classifier-free guidance at sampling, ``x1 = c + s (c - u)``; 0 = off.
        ema_decay: decay of the weight average used for sampling (0 = no EMA).
        face_weight: weight of the face MSE in the total loss.
        audio_config: the instantiable config of the audio encoder the model was trained with
            (``conf/audio``), saved so that generation from a speech file computes the same features.

    After training on a :class:`~globaldiff.data.Beat2DataModule`, :attr:`speaker_rest_joints`
    holds the rest joints of every training speaker (saved in the checkpoint): the speakers the
    model can be asked for, and the body each is rendered with.
    """

    def __init__(
        self,
        network: TwoStreamFlowNet | None = None,
        face: FaceTransformer | None = None,
        losses: ConstraintLosses | None = None,
        representation: str = "global",
        flow: FlowMatching | None = None,
        vae_ckpt_path: str | None = None,
        lr: float = 2e-4,
        weight_decay: float = 0.0,
        warmup_steps: int = 100,
        cond_drop_prob: float = 0.1,
        guidance_scale: float = 0.0,
        ema_decay: float = 0.999,
        face_weight: float = 1.0,
        seed_frames: int = 8,
        network_config: dict[str, Any] | None = None,
        face_config: dict[str, Any] | None = None,
        loss_weights: dict[str, Any] | None = None,
        flow_config: dict[str, Any] | None = None,
        audio_config: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        # Rebuild from plain configs when loaded from a checkpoint (the modules are not pickled).
        network = network if network is not None else TwoStreamFlowNet(**network_config)
        if face is None and face_config is not None:
            face = FaceTransformer(**face_config)
        losses = losses if losses is not None else ConstraintLosses(**(loss_weights or {}))
        flow = flow if flow is not None else FlowMatching(**(flow_config or {}))
        self.save_hyperparameters(
            {
                "network_config": network.config,
                "face_config": face.config if face is not None else None,
                "loss_weights": {
                    **losses.weights,
                    "beta": losses.position_loss.beta,
                    "derivative_weight": losses.position_loss.derivative_weight,
                    "anchor_distance": losses.anchor_distance,
                },
                "flow_config": {
                    "sigma_min": flow.sigma_min,
                    "steps": flow.steps,
                    "solver": flow.solver,
                },
                "representation": representation,
                "vae_ckpt_path": vae_ckpt_path,
                "lr": lr,
                "weight_decay": weight_decay,
                "warmup_steps": warmup_steps,
                "cond_drop_prob": cond_drop_prob,
                "guidance_scale": guidance_scale,
                "ema_decay": ema_decay,
                "face_weight": face_weight,
                "seed_frames": seed_frames,
                "audio_config": audio_config,
            }
        )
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

    # ------------------------------------------------------------------ setup
    def _attach_vae(self, path: str) -> None:
        from .vae_module import MotionVAEModule

        if not Path(path).is_file():
            raise FileNotFoundError(f"VAE checkpoint not found: {path} (vae_ckpt_path)")
        self.attach_vae(MotionVAEModule.load_from_checkpoint(path, map_location="cpu"), source=path)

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
        motion = self.motion_norm.normalize(batch["motion"])
        seed = motion[:, : self.hparams.seed_frames]
        audio = self.audio_norm.normalize(batch["audio"])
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
            drop = torch.rand(batch_size, device=motion.device) < self.hparams.cond_drop_prob
        pred = self.network(x_t, t, audio, batch["speaker"], seed, drop)
        terms = dict(
            self.losses(
                pred_normalized=pred,
                target_normalized=motion,
                pred_raw=self.motion_norm.denormalize(pred),
                target_raw=batch["motion"],
                seed_normalized=seed,
                rest_joints=batch["rest_joints"],
                representation=self.representation,
            )
        )
        if self.face is not None and self.hparams.face_weight > 0:
            face_pred = self.face(audio, batch["speaker"])
            terms["face"] = F.mse_loss(
                face_pred, self.expression_norm.normalize(batch["expressions"])
            )
            terms["loss"] = terms["loss"] + self.hparams.face_weight * terms["face"]
        return terms

    def _step(self, batch: MotionBatch, stage: str) -> torch.Tensor:
        terms = self.compute_losses(batch, train=stage == "train")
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
        optimizer = torch.optim.AdamW(
            params, lr=self.hparams.lr, weight_decay=self.hparams.weight_decay
        )
        warmup = max(1, int(self.hparams.warmup_steps))
        scheduler = torch.optim.lr_scheduler.LambdaLR(
            optimizer, lambda step: min(1.0, (step + 1) / warmup)
        )
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": scheduler, "interval": "step"},
        }

    # ------------------------------------------------------------------ sampling
    def sampling_network(self, precision: str = "32") -> nn.Module:
        """The EMA weights (or the raw ones without EMA), in float32 or as a cached bfloat16 copy.

        bfloat16 roughly halves CPU sampling time on processors with bf16 matrix units (AMX,
        AVX512-BF16) at about 1% relative error per network evaluation; the ODE itself is always
        integrated in float32.
        """
        net = self.ema if self.ema is not None else self.network
        if precision in ("32", "32-true", "fp32"):
            return net
        if precision not in ("bf16", "bf16-true"):
            raise ValueError(f"precision must be '32' or 'bf16', got {precision!r}")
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
    ) -> torch.Tensor:
        """One window in normalised space: ``audio (B, W, F)`` normalised, ``seed (B, S, 333)``
        normalised -> ``(B, W, 333)``. The condition is encoded once for all solver steps, and the
        conditional and unconditional passes of guidance share one batch."""
        net = self.sampling_network(precision)
        dtype = next(net.parameters()).dtype
        scale = self.hparams.guidance_scale if guidance_scale is None else guidance_scale
        batch = audio.shape[0]
        audio, seed = audio.to(dtype), seed.to(dtype)
        if scale:
            drop = torch.cat(
                (torch.zeros(batch, dtype=torch.bool), torch.ones(batch, dtype=torch.bool))
            ).to(audio.device)
            condition = net.condition(
                audio.repeat(2, 1, 1), speaker.repeat(2), seed.repeat(2, 1, 1), drop
            )

            def denoise(x_t, t):
                both = net.denoise(x_t.to(dtype).repeat(2, 1, 1), t.repeat(2), condition).float()
                cond, uncond = both.chunk(2)
                return cond + scale * (cond - uncond)
        else:
            condition = net.condition(audio, speaker, seed)

            def denoise(x_t, t):
                return net.denoise(x_t.to(dtype), t, condition).float()

        shape = (batch, audio.shape[1], MOTION_DIM)
        return self.flow.sample(denoise, shape, audio.device, generator, steps, solver)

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
        axis-angle) and ``trans (B, T, 3)``, and ``expressions (B, T, 100)``. Deterministic for ``seed``.
        ``precision="bf16"`` samples with a bfloat16 copy of the network (see :meth:`sampling_network`)."""
        was_training = self.training
        self.eval()
        frames = self.hparams.seed_frames
        audio_n = self.audio_norm.normalize(audio)
        if seed_motion is None:
            seed_n = torch.zeros(audio.shape[0], frames, MOTION_DIM, device=audio.device)
        else:
            seed_n = self.motion_norm.normalize(seed_motion)
        generator = torch.Generator(device=audio.device).manual_seed(seed)

        def window_fn(audio_window, seed_window):
            return self.sample_window(
                audio_window, speaker, seed_window, generator, steps, solver, guidance_scale,
                precision,
            )  # fmt: skip

        motion_n = stream_windows(window_fn, audio_n, seed_n, window, frames, progress)
        motion = orthonormalize_frames(self.motion_norm.denormalize(motion_n))
        poses, translation = self.representation.to_axis_angle(motion)
        out = {"motion": motion, "poses": poses, "trans": translation}
        if self.face is not None:
            face = overlap_windows(lambda a: self.face(a, speaker), audio_n, window, frames)
            out["expressions"] = self.expression_norm.denormalize(face)
        self.train(was_training)
        return out
