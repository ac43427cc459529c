"""Training of the FGD evaluator (a motion autoencoder over local 6D rotations, one feature row per
16 frames), and the features FGD compares.

The main evaluator (``part="all"``) reads all 55 joints; the part evaluators (``part="body"``,
``part="hands"``, the generator's two streams) read only that group's joints, so that FGD can say
*where* two models differ (``metrics.part_evaluators``, ``docs/metrics.md``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F

from ..data.windows import MotionBatch
from ..kinematics import SMPLX_JOINT_GROUPS, SMPLX_NUM_JOINTS
from ..models.blocks import Normalizer
from ..models.evaluator import MotionAutoencoder
from ..representation import MotionRepresentation
from .optim import adamw, configured_optimizers, upgrade_legacy

__all__ = [
    "EVALUATOR_PARTS",
    "INPUT_NORMS",
    "EvaluatorModule",
    "evaluator_input_dim",
    "load_evaluator",
    "part_joints",
]

# How the evaluator's input is scaled before the encoder (see EvaluatorModule):
INPUT_NORMS = ("raw", "global", "channel")
# The joints an evaluator reads: all 55 (the FGD of the tables), or one of the generator's streams.
EVALUATOR_PARTS = ("all", "body", "hands")


def part_joints(part: str) -> tuple[int, ...]:
    """The SMPL-X joints of evaluator ``part``: all 55, ``body`` (0-24: everything but the
    fingers, the generator's body stream) or ``hands`` (25-54, the hand stream)."""
    if part not in EVALUATOR_PARTS:
        raise ValueError(f"evaluator part must be one of {EVALUATOR_PARTS}, got {part!r}")
    return tuple(range(SMPLX_NUM_JOINTS)) if part == "all" else SMPLX_JOINT_GROUPS[part]


def evaluator_input_dim(part: str) -> int:
    """Values per frame an evaluator of ``part`` reads: 6 (a 6D rotation) per joint."""
    return 6 * len(part_joints(part))


class EvaluatorModule(L.LightningModule):
    """Autoencoder training, and the features FGD compares.

    ``representation`` is that of the training data; :meth:`sequence_features` takes frames in any
    representation, since everything is converted to local 6D first. ``part`` picks the joints
    read (:func:`part_joints`); the autoencoder's ``input_dim`` must be 6 per joint of it.

    ``input_norm`` says how local 6D is scaled before the encoder:

    - ``"global"`` (the default): the training mean per channel removed and one scale for all
      channels (the root mean square of the per-channel standard deviations): every channel
      keeps its weight in rotation units, as in EMAGE's evaluator, but the input is centred and
      of unit scale, so the autoencoder trains in a few hundred steps;
    - ``"raw"``: unchanged, as EMAGE's evaluator reads it; measured here it did not learn in
      1500 steps (its reconstruction stayed worse than the mean frame's, and its features
      collapsed), so it is kept only for comparison;
    - ``"channel"``: per-channel standardisation with the standard deviation floored at
      ``std_floor``. A channel that never varies in training (a single-axis joint's other axes)
      then has std ``std_floor``, and any movement of it by a model lands ``1 / std_floor``
      standard deviations away: this is what made the old ruler (floor 1e-4) punish the global
      representation. Kept for the measurement that chose the default (``docs/metrics.md``).
    """

    def __init__(
        self,
        autoencoder: MotionAutoencoder | None = None,
        representation: str = "global",
        optimizer: Any = None,
        input_norm: str = "global",
        std_floor: float = 1e-2,
        autoencoder_config: dict[str, Any] | None = None,
        part: str = "all",
        **legacy: Any,
    ) -> None:
        super().__init__()
        optimizer, _ = upgrade_legacy(legacy, optimizer, None, adamw(3e-4), type(self).__name__)
        if input_norm not in INPUT_NORMS:
            raise ValueError(f"input_norm must be one of {INPUT_NORMS}, got {input_norm!r}")
        joints = part_joints(part)
        autoencoder = (
            autoencoder if autoencoder is not None else MotionAutoencoder(**autoencoder_config)
        )
        input_dim = evaluator_input_dim(part)
        if autoencoder.config["input_dim"] != input_dim:
            raise ValueError(
                f"the {part!r} evaluator reads {len(joints)} joints ({input_dim} values a frame), "
                f"but its autoencoder takes input_dim={autoencoder.config['input_dim']}"
            )
        hparams = {
            "autoencoder_config": autoencoder.config,
            "representation": representation,
            "optimizer": optimizer,
            "input_norm": input_norm,
            "std_floor": std_floor,
        }
        if part != "all":  # the main evaluator's hyper-parameters stay as they always were
            hparams["part"] = part
        self.save_hyperparameters(hparams)
        self.part = part
        self.autoencoder = autoencoder
        self.representation = MotionRepresentation(representation)
        # The local 6D channels of the part's joints, in joint order.
        channels = torch.tensor([6 * j + c for j in joints for c in range(6)])
        self.register_buffer("channels", channels, persistent=False)
        self.normalizer = Normalizer(input_dim)
        # Per-channel variance of the training data (raw 6D units): the denominator of the
        # relative reconstruction error reported as val/recon_rel.
        self.register_buffer("data_variance", torch.ones(input_dim))
        self.validation_summary: dict[str, float] = {}

    @classmethod
    def from_config(cls, cfg: Any, audio_dim: int | None = None) -> EvaluatorModule:
        """The evaluator stage of a composed config: ``task.module`` over ``model.evaluator``,
        sized for the joints of ``task.module.part`` (all, body or hands; it reads no audio)."""
        from hydra.utils import instantiate

        input_dim = evaluator_input_dim(cfg.task.module.get("part", "all"))
        autoencoder = instantiate(cfg.model.evaluator, input_dim=input_dim)
        return instantiate(
            cfg.task.module, autoencoder=autoencoder, representation=cfg.representation.kind
        )

    @property
    def feature_dim(self) -> int:
        return self.autoencoder.feature_dim

    @property
    def row_frames(self) -> int:
        return self.autoencoder.row_frames

    def setup(self, stage: str) -> None:
        datamodule = (
            getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        )
        if datamodule is None or bool(self.normalizer.fitted):
            return
        # Statistics of local 6D over the training split, read straight from the cache.
        motion = datamodule.datasets["train"].arrays.motion
        total, total_sq, count = 0.0, 0.0, 0
        for start in range(0, len(motion), 8192):
            # np.array copies: the slice of the read-only memory map (np.asarray's view of it)
            # is no array torch may wrap
            chunk = torch.from_numpy(np.array(motion[start : start + 8192], dtype=np.float64))
            rot6d = self.part_rot6d(self.representation.local_rot6d(chunk))
            total, total_sq, count = (
                total + rot6d.sum(0),
                total_sq + (rot6d * rot6d).sum(0),
                count + len(rot6d),
            )
        mean = total / count
        variance = (total_sq / count - mean * mean).clamp_min(0)
        self.fit_input_norm(mean.float(), variance.float())

    def fit_input_norm(self, mean: torch.Tensor, variance: torch.Tensor) -> None:
        """Set the input scaling of ``hparams.input_norm`` from training-split moments ``(D,)`` of
        the part's local 6D (``D = 330`` for all joints)."""
        self.data_variance.copy_(variance)
        norm = self.hparams.input_norm
        if norm == "raw":
            self.normalizer.set_stats(torch.zeros_like(mean), torch.ones_like(mean))
        elif norm == "global":
            scale = variance.mean().sqrt().clamp_min(1e-8)
            self.normalizer.set_stats(mean, torch.full_like(mean, float(scale)))
        else:
            floor = float(self.hparams.std_floor)
            self.normalizer.set_stats(mean, variance.sqrt().clamp_min(floor))

    def part_rot6d(self, rot6d: torch.Tensor) -> torch.Tensor:
        """The part's channels ``(..., D)`` of local 6D ``(..., 330)`` (all of them for ``all``)."""
        if self.part == "all":
            return rot6d
        return rot6d.index_select(-1, self.channels.to(rot6d.device))

    def _frames(self, batch: MotionBatch) -> torch.Tensor:
        rot6d = self.part_rot6d(self.representation.local_rot6d(batch["motion"]))
        usable = rot6d.shape[1] // self.row_frames * self.row_frames
        if usable == 0:
            raise ValueError(
                f"evaluator training windows must be at least {self.row_frames} frames, got "
                f"{rot6d.shape[1]} (data.window)"
            )
        return rot6d[:, :usable]

    def _step(self, batch: MotionBatch, stage: str) -> torch.Tensor:
        raw = self._frames(batch)
        inputs = self.normalizer.normalize(raw)
        output = self.autoencoder(inputs)
        loss = F.mse_loss(output, inputs)
        size = len(raw)
        self.log(f"{stage}/loss", loss, prog_bar=True, batch_size=size, sync_dist=stage != "train")
        if stage != "train":
            error = (self.normalizer.denormalize(output) - raw).square().mean(dim=(0, 1))
            self.log(f"{stage}/recon_mse", error.mean(), batch_size=size, sync_dist=True)
            relative = error.sum() / self.data_variance.sum().clamp_min(1e-12)
            self.log(f"{stage}/recon_rel", relative, batch_size=size, sync_dist=True)
        return loss

    def training_step(self, batch: MotionBatch, batch_idx: int) -> torch.Tensor:
        return self._step(batch, "train")

    def validation_step(self, batch: MotionBatch, batch_idx: int) -> torch.Tensor:
        return self._step(batch, "val")

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # The reconstruction error of the weights being saved, so every evaluator checkpoint says
        # how well it fits (the last validation's values; results.json reports them).
        metrics = self.trainer.callback_metrics if self._trainer is not None else {}
        summary = {k: float(v) for k, v in metrics.items() if k.startswith("val/")}
        summary["global_step"] = int(self.global_step)
        checkpoint["validation_summary"] = summary

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        self.validation_summary = dict(checkpoint.get("validation_summary") or {})

    def configure_optimizers(self):
        return configured_optimizers(
            self.autoencoder.parameters(), self.hparams.optimizer, None, self._trainer
        )

    def local_rot6d_features(self, rot6d: torch.Tensor) -> torch.Tensor:
        """Features ``(T // 16, feature_dim)`` of one whole sequence of the part's local 6D
        ``(T, D)`` (:meth:`part_rot6d`; ``(T, 330)`` for all joints),
        encoded in one pass (every row sees its neighbours); the last ``T % 16`` frames are
        dropped, as EMAGE drops ``T % 32``. Row ``r`` covers frames ``[16 r, 16 r + 16)``."""
        usable = (len(rot6d) // self.row_frames) * self.row_frames
        if usable == 0:
            return rot6d.new_zeros(0, self.feature_dim, dtype=torch.float64)
        inputs = self.normalizer.normalize(rot6d[:usable].float())[None]
        return self.autoencoder.features(inputs)[0].double()

    @torch.no_grad()
    def sequence_features(
        self, frames: torch.Tensor, representation: MotionRepresentation
    ) -> torch.Tensor:
        """:meth:`local_rot6d_features` of one whole sequence ``(T, 333)`` in ``representation``."""
        was_training = self.autoencoder.training
        self.autoencoder.eval()
        try:
            rot6d = representation.local_rot6d(frames.float())
            return self.local_rot6d_features(self.part_rot6d(rot6d))
        finally:
            self.autoencoder.train(was_training)


def load_evaluator(path: str | Path | None) -> EvaluatorModule | None:
    """The FGD evaluator checkpoint at ``path`` in eval mode, or ``None`` for no path."""
    if path is None:
        return None
    if not Path(path).is_file():
        raise FileNotFoundError(
            f"FGD evaluator checkpoint not found: {path} (evaluator_ckpt_path=; train one with "
            "`globaldiff-train task=evaluator`, or pass evaluator_ckpt_path=auto)"
        )
    from ..rulers import is_weights_file, load_module

    if is_weights_file(path):  # a shipped ruler (globaldiff.rulers), or one exported like it
        return load_module(EvaluatorModule, path)
    from ..utils.checkpoint import check_checkpoint

    check_checkpoint(path, "evaluator_ckpt_path")
    evaluator = EvaluatorModule.load_from_checkpoint(path, map_location="cpu").eval()
    evaluator.source = {"checkpoint": str(path)}
    return evaluator
