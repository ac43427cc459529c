"""Pretraining of the multi-scale motion VAE, and the frozen encoder the generator's ``L_m`` uses.

Training (one step, ``x`` the raw motion of a :class:`~globaldiff.data.windows.MotionBatch`, as the
official VAEs read it, or ``normalise(motion)`` with ``input_normalization="channel"``)::

    x_in  = x with each frame replaced by the learned mask token with probability ``mask_prob``
    out   = vae(x_in, sample=True)
    loss  = recon_weight    * smooth_l1(out.recon, x)                       (input space)
          + velocity_weight * smooth_l1(diff_t out.recon, diff_t x)         (the same space)
          + position_weight * l1(positions(denorm(out.recon)), positions(motion))   (metres)
          + kl_weight * min(1, global_step / kl_warmup_steps) * mean KL over both scales

The target is always the clean ``x``: masked-frame training makes the encoder infer a frame from
its neighbours, so its latents describe motion dynamics rather than copying single frames, and
they stay meaningful for the imperfect frames a generator produces. Positions go through the same
:class:`~globaldiff.representation.MotionRepresentation` as the data (global additive form, or
chained FK for the local ablation) with each window's own (possibly mirrored) rest joints. The KL
is an element mean, so ``kl_weight=1e-4`` makes the latents close to an autoencoder's, lightly
regularised; its warm-up keeps the KL from collapsing the posterior before the decoder learns.

The module owns a :class:`~globaldiff.models.blocks.Normalizer`: it is filled from
``trainer.datamodule.stats`` at ``setup`` (unless already fitted) and travels in every checkpoint,
so :meth:`MotionVAEModule.latents` takes *raw* motion, exactly like the batches.

Checkpoints reload with ``MotionVAEModule.load_from_checkpoint(path)`` alone: the network is not
pickled into the hyperparameters; its constructor arguments are (``vae_config``) and the module
rebuilds it from them.

Use inside the generator (``L_m``)::

    vae = MotionVAEModule.load_from_checkpoint(path).frozen()   # eval, no parameter grads
    target = vae.latents(gt_motion)          # (B, T, 333) raw -> [(B, T/2, C), (B, T/4, C)]
    pred = vae.latents(predicted_motion)     # gradients flow into predicted_motion only
    loss_m = sum(F.smooth_l1_loss(p, t) for p, t in zip(pred, target))

A frozen module stays in eval mode even when a parent module calls ``.train()`` on it (Lightning
does at the start of every fit); the parent should give its optimizer only parameters with
``requires_grad`` (the frozen VAE's are excluded that way).
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
import torch.nn.functional as F

from ..data.windows import MotionBatch
from ..kinematics import Skeleton
from ..models.blocks import Normalizer
from ..models.vae import MultiScaleMotionVAE
from ..representation import MotionRepresentation
from .optim import adamw, configured_optimizers, upgrade_legacy

__all__ = ["MotionVAEModule"]


class MotionVAEModule(L.LightningModule):
    """LightningModule that pretrains a :class:`MultiScaleMotionVAE` on BEAT2 motion windows.

    Args:
        vae: the network; ``None`` builds one from ``vae_config`` (checkpoint reload, configs).
        representation: ``"global"`` or ``"local"``; must match the data's.
        optimizer: a ``_partial_`` optimizer config or partial (``None``: AdamW 2e-4);
            checkpoints with the old ``lr`` / ``weight_decay`` load into the same config
            (:mod:`globaldiff.lightning.optim`).
        kl_weight: final weight of the KL term; reached linearly over ``kl_warmup_steps``.
        mask_prob: per-frame probability of replacing an input frame by the mask token (training;
            0.8 in the official code).
        input_normalization: ``"none"`` (raw frames, the official code) or ``"channel"``
            (per-channel standardisation with the training split's statistics).
        recon_weight, velocity_weight, position_weight: weights of the other terms.
        vae_config: constructor arguments of the network (``MultiScaleMotionVAE.config``); stored in
            the hyperparameters whatever was passed, so checkpoints rebuild the same network.
    """

    def __init__(
        self,
        vae: MultiScaleMotionVAE | None = None,
        representation: str = "global",
        optimizer: Any = None,
        kl_weight: float = 1e-4,
        kl_warmup_steps: int = 1000,
        mask_prob: float = 0.8,
        input_normalization: str = "none",
        recon_weight: float = 1.0,
        velocity_weight: float = 1.0,
        position_weight: float = 1.0,
        vae_config: dict[str, Any] | None = None,
        **legacy: Any,
    ) -> None:
        super().__init__()
        optimizer, _ = upgrade_legacy(legacy, optimizer, None, adamw(2e-4), type(self).__name__)
        legacy.clear()  # upgraded into optimizer; save_hyperparameters would store them again
        if not 0.0 <= mask_prob < 1.0:
            raise ValueError(f"mask_prob must be in [0, 1), got {mask_prob}")
        if input_normalization not in ("none", "channel"):
            raise ValueError(
                f"input_normalization must be 'none' or 'channel', got {input_normalization!r}"
            )
        if vae is None:
            vae = MultiScaleMotionVAE(**dict(vae_config or {}))
        elif vae_config is not None and dict(vae_config) != vae.config:
            raise ValueError(
                f"vae_config {dict(vae_config)} does not describe the given network {vae.config}"
            )
        # save_hyperparameters reads the constructor's local variables when it is called, so the
        # network's full config (defaults included) is what gets saved, never the network itself.
        vae_config = dict(vae.config)
        self.save_hyperparameters(ignore=["vae", "legacy"])
        self.vae = vae
        self.representation = MotionRepresentation(representation)
        self.normalizer = Normalizer(vae.motion_dim)
        self._frozen = False

    @classmethod
    def from_config(cls, cfg: Any, audio_dim: int | None = None) -> MotionVAEModule:
        """The VAE stage of a composed config: ``task.module`` over ``model.vae``, in the
        config's representation (it reads no audio)."""
        from hydra.utils import instantiate

        return instantiate(
            cfg.task.module, vae=instantiate(cfg.model.vae), representation=cfg.representation.kind
        )

    # ------------------------------------------------------------------ setup
    def setup(self, stage: str) -> None:
        datamodule = getattr(self.trainer, "datamodule", None) if self._trainer else None
        data_repr = getattr(datamodule, "representation", None)
        if (
            isinstance(data_repr, MotionRepresentation)
            and data_repr.kind != self.representation.kind
        ):
            raise ValueError(
                f"the data is in the {data_repr.kind!r} representation but this VAE is "
                f"configured for {self.representation.kind!r}"
            )
        if bool(self.normalizer.fitted):
            return  # from a checkpoint, or set by hand: never silently replaced
        stats = getattr(datamodule, "stats", None)
        if stats is None or "motion_mean" not in stats:
            raise RuntimeError(
                "MotionVAEModule needs motion statistics: fit with a datamodule that has "
                "`stats` (Beat2DataModule) or call module.normalizer.set_stats(mean, std) first"
            )
        self.normalizer.set_stats(stats["motion_mean"], stats["motion_std"])

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # VAEs saved before input_normalization existed were trained on normalised frames.
        if "input_normalization" not in checkpoint.get("hyper_parameters", {}):
            self.hparams.input_normalization = "channel"

    def _to_input(self, motion_raw: torch.Tensor) -> torch.Tensor:
        return self.normalizer.to_space(motion_raw, self.hparams.input_normalization)

    def _from_input(self, x: torch.Tensor) -> torch.Tensor:
        return self.normalizer.from_space(x, self.hparams.input_normalization)

    # ------------------------------------------------------------------ freezing
    def frozen(self) -> MotionVAEModule:
        """Eval mode for good and no parameter gradients; returns ``self`` (for chaining).

        Gradients still flow through the network to the *inputs* of :meth:`latents`.
        """
        self._frozen = True
        self.requires_grad_(False)
        return self.eval()

    def freeze(self) -> MotionVAEModule:  # Lightning's name for the same thing
        return self.frozen()

    def unfreeze(self) -> MotionVAEModule:
        self._frozen = False
        self.requires_grad_(True)
        return self.train()

    def train(self, mode: bool = True) -> MotionVAEModule:
        # A parent module's .train() recurses into its children: keep a frozen encoder in eval so
        # L_m never sees dropout noise (or a transformer's training-mode path).
        return super().train(mode and not self._frozen)

    # ------------------------------------------------------------------ inference
    def latents(self, motion_raw: torch.Tensor) -> list[torch.Tensor]:
        """Encoder means of raw motion ``(B, T, 333)`` -> ``[(B, T/2, C), (B, T/4, C)]``.

        Normalises with the module's own statistics. Differentiable with respect to
        ``motion_raw``; works under ``torch.no_grad()`` too.
        """
        return self.vae.latent_means(self._to_input(motion_raw))

    def reconstruct(self, motion_raw: torch.Tensor) -> torch.Tensor:
        """Deterministic reconstruction (latent means) of raw motion ``(B, T, 333)``, raw units."""
        out = self.vae(self._to_input(motion_raw), sample=False)
        return self._from_input(out["recon"])

    # ------------------------------------------------------------------ losses
    def current_kl_weight(self) -> float:
        """``kl_weight`` ramped linearly from 0 over the first ``kl_warmup_steps`` steps."""
        warmup = int(self.hparams.kl_warmup_steps)
        ramp = 1.0 if warmup <= 0 else min(1.0, self.global_step / warmup)
        return float(self.hparams.kl_weight) * ramp

    def _positions(self, frames: torch.Tensor, rest_joints: torch.Tensor) -> torch.Tensor:
        """Raw frames ``(B, T, 333)``, rest joints ``(B, 55, 3)`` -> positions ``(B, T, 55, 3)``."""
        skeleton = Skeleton.smplx(rest_joints[:, None].to(frames.dtype))
        return self.representation.positions(frames, skeleton)

    def losses(self, batch: MotionBatch, train: bool = True) -> dict[str, torch.Tensor]:
        """All loss terms (unweighted) and their weighted sum ``"loss"``, as scalars.

        ``train=True``: masked input frames and sampled latents; ``False``: clean input and the
        latent means (validation). Keys: ``loss``, ``loss_recon``, ``loss_velocity``,
        ``loss_position``, ``loss_kl``.
        """
        hp = self.hparams
        motion = batch["motion"]  # (B, T, D) raw
        x = self._to_input(motion)
        frame_mask = None
        if train:
            frame_mask = torch.rand(x.shape[:2], device=x.device) < float(hp.mask_prob)
        out = self.vae(x, sample=train, frame_mask=frame_mask)
        recon = out["recon"]

        loss_recon = F.smooth_l1_loss(recon, x)
        loss_velocity = F.smooth_l1_loss(recon.diff(dim=1), x.diff(dim=1))
        rest = batch["rest_joints"]
        with torch.no_grad():
            target_positions = self._positions(motion, rest)
        positions = self._positions(self._from_input(recon), rest)
        loss_position = F.l1_loss(positions, target_positions)
        loss_kl = torch.stack(
            [self.vae.kl_divergence(m, lv) for m, lv in zip(out["mu"], out["logvar"], strict=True)]
        ).mean()

        loss = (
            hp.recon_weight * loss_recon
            + hp.velocity_weight * loss_velocity
            + hp.position_weight * loss_position
            + self.current_kl_weight() * loss_kl
        )
        return {
            "loss": loss,
            "loss_recon": loss_recon,
            "loss_velocity": loss_velocity,
            "loss_position": loss_position,
            "loss_kl": loss_kl,
        }

    # ------------------------------------------------------------------ Lightning hooks
    def training_step(self, batch: MotionBatch, batch_idx: int) -> torch.Tensor:
        terms = self.losses(batch, train=True)
        self.loss_terms = terms  # what NonFiniteGuard checks before the backward pass
        size = batch["motion"].shape[0]
        self.log("train/loss", terms["loss"], prog_bar=True, batch_size=size)
        for name in ("loss_recon", "loss_velocity", "loss_position", "loss_kl"):
            self.log(f"train/{name}", terms[name], batch_size=size)
        self.log("train/kl_weight", self.current_kl_weight(), batch_size=size)
        return terms["loss"]

    def validation_step(self, batch: MotionBatch, batch_idx: int) -> None:
        terms = self.losses(batch, train=False)
        size = batch["motion"].shape[0]
        for name, value in terms.items():
            self.log(f"val/{name}", value, prog_bar=name == "loss", batch_size=size, sync_dist=True)

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return configured_optimizers(
            self.vae.parameters(), self.hparams.optimizer, None, self._trainer
        )
