"""Evaluating a generator on whole recordings: the shared runner, the training callback, and the
LightningModule behind ``globaldiff-eval``.

Recordings are sharded over processes without padding (rank ``r`` takes recordings ``r, r + W,
...``), and every metric state is summed across processes, so ``trainer=ddp_sim`` prints exactly the
numbers one process prints.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler

from ..data.audio import load_audio
from ..evaluation import BASELINES, MotionEvaluation
from ..utils import atomic_output
from .evaluator_module import EvaluatorModule
from .generator_module import GlobalDiffModule

__all__ = ["EvaluationCallback", "EvaluationRun", "evaluate_recordings", "load_mean_speed"]


def load_mean_speed(path: str | Path | None) -> np.ndarray | None:
    """BEAT2's per-joint mean speed ``(55,)`` (``mean_vel_smplxflame_30.npy``), or ``None``."""
    if path is None:
        return None
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mean joint speed file not found: {path} (mean_speed_path)")
    speed = np.load(path)
    if speed.shape != (55,):
        raise ValueError(f"{path}: expected 55 per-joint mean speeds, got shape {speed.shape}")
    return speed.astype(np.float32)


def training_mean_speed(recordings: list[dict[str, Any]], representation) -> np.ndarray:
    """Per-joint mean speed ``(55,)`` over ``recordings`` (a data module's training split): the
    BeatAlign normaliser of BEAT2's ``mean_vel_smplxflame_30.npy``, computed the same way for any
    corpus (the synthetic one has no such file)."""
    from ..kinematics import Skeleton
    from ..metrics.beat_align import joint_speed

    total, frames = np.zeros(55), 0
    with torch.no_grad():
        for recording in recordings:
            skeleton = Skeleton.smplx(recording["rest_joints"].float())
            positions = representation.positions(recording["motion"].float(), skeleton)
            speed = joint_speed(positions.numpy())
            total += speed.sum(axis=0)
            frames += len(speed)
    if frames == 0:
        raise ValueError("no training recordings to compute the mean joint speed from")
    return (total / frames).astype(np.float32)


def _rank_and_world() -> tuple[int, int]:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


def evaluate_recordings(
    generator: GlobalDiffModule,
    recordings: list[dict[str, Any]],
    evaluation: MotionEvaluation,
    indices: list[int],
    mean_pose: torch.Tensor,
    seed: int = 0,
    steps: int | None = None,
    precision: str = "32",
) -> None:
    """Generate the recordings ``indices`` (from their audio and first true frames) and update
    ``evaluation`` with the model and every baseline."""
    representation = generator.representation
    frames_seed = generator.hparams.seed_frames
    for index in indices:
        recording = recordings[index]
        device = generator.device
        audio = recording["audio"][None].to(device)
        out = generator.generate(
            audio, torch.tensor([recording["speaker"]], device=device),
            recording["motion"][None, :frames_seed].to(device), seed=seed + index, steps=steps,
            precision=precision,
        )  # fmt: skip
        length = len(recording["motion"])
        donor = recordings[(index + 1) % len(recordings)]["motion"]  # random-clip baseline
        clip = donor[torch.arange(length) % len(donor)]
        expressions = out["expressions"][0].cpu() if "expressions" in out else None
        predictions = {
            "model": (out["motion"][0].cpu(), representation, expressions),
            "random_clip": (clip, representation, None),
            "mean_pose": (mean_pose.expand(length, -1), representation, None),
        }
        waveform = load_audio(recording["wav"])
        evaluation.update(recording, representation, predictions, waveform=waveform)


def evaluate_split(
    generator: GlobalDiffModule,
    evaluator: EvaluatorModule,
    recordings: list[dict[str, Any]],
    seed: int = 0,
    steps: int | None = None,
    precision: str = "32",
    mean_speed: np.ndarray | None = None,
    face_model_path: str | None = None,
) -> dict[str, float]:
    """Every metric of the model and its baselines over whole ``recordings``, in this process
    alone (no Trainer, no process group): what a job reports after training."""
    evaluation = _make_evaluation(generator, evaluator, mean_speed, face_model_path)
    evaluate_recordings(
        generator, recordings, evaluation, list(range(len(recordings))), _mean_pose(generator),
        seed, steps, precision,
    )  # fmt: skip
    return {
        k: int(v) if k.startswith("num_") else float(v) for k, v in evaluation.compute().items()
    }


def _make_evaluation(
    generator: GlobalDiffModule,
    evaluator: EvaluatorModule,
    mean_speed,
    face_model_path: str | None = None,
) -> MotionEvaluation:
    face_vertices = None
    if face_model_path is not None:
        from ..metrics import SmplxFaceVertices

        face_vertices = SmplxFaceVertices(face_model_path)
    return MotionEvaluation(
        evaluator.sequence_features, evaluator.feature_dim, mean_speed=mean_speed,
        baselines=BASELINES, with_face=generator.face is not None, face_vertices=face_vertices,
    )  # fmt: skip


def _mean_pose(generator: GlobalDiffModule) -> torch.Tensor:
    from .generator_module import orthonormalize_frames

    return orthonormalize_frames(generator.motion_norm.mean.detach().cpu()[None])[0]


class EvaluationCallback(L.Callback):
    """Every ``every_n_epochs`` validation epochs (and at test), evaluate whole sequences and log
    ``{split}/fgd``, ``{split}/beat_align``, ... so a ``ModelCheckpoint`` can monitor ``val/fgd``."""

    def __init__(
        self,
        evaluator_ckpt_path: str,
        every_n_epochs: int = 5,
        max_sequences: int | None = None,
        steps: int | None = None,
        mean_speed_path: str | None = None,
        precision: str = "32",
        face_model_path: str | None = None,
    ) -> None:
        if not evaluator_ckpt_path or not Path(evaluator_ckpt_path).is_file():
            raise FileNotFoundError(
                f"FGD evaluator checkpoint not found: {evaluator_ckpt_path!r}; train one with "
                "`globaldiff-train task=evaluator` and pass evaluator_ckpt_path=<run>/checkpoints/last.ckpt"
            )
        self.evaluator = EvaluatorModule.load_from_checkpoint(
            evaluator_ckpt_path, map_location="cpu"
        ).eval()
        self.every_n_epochs, self.max_sequences, self.steps, self.precision = (
            every_n_epochs,
            max_sequences,
            steps,
            precision,
        )
        self.mean_speed = load_mean_speed(mean_speed_path)
        self.face_model_path = face_model_path

    def _run(self, trainer: L.Trainer, module: GlobalDiffModule, split: str) -> None:
        recordings = trainer.datamodule.recordings(split)[: self.max_sequences]
        rank, world = trainer.global_rank, trainer.world_size
        evaluation = _make_evaluation(module, self.evaluator, self.mean_speed, self.face_model_path)
        evaluate_recordings(
            module,
            recordings,
            evaluation,
            list(range(rank, len(recordings), world)),
            _mean_pose(module),
            steps=self.steps,
            precision=self.precision,
        )
        for key, value in evaluation.compute().items():
            module.log(f"{split}/{key}", float(value), rank_zero_only=False, sync_dist=False)

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or (trainer.current_epoch + 1) % self.every_n_epochs:
            return
        self._run(trainer, pl_module, "val")

    def on_test_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._run(trainer, pl_module, "test")


class _StridedRecordings(Sampler[int]):
    """Rank ``r`` of ``W`` takes items ``r, r + W, ...``: no padding, no repeats (unlike
    ``DistributedSampler``), so summed metric states equal one process's."""

    def __init__(self, size: int) -> None:
        self.size = size

    def __iter__(self):
        rank, world = _rank_and_world()
        return iter(range(rank, self.size, world))

    def __len__(self) -> int:
        rank, world = _rank_and_world()
        return len(range(rank, self.size, world))


class EvaluationRun(L.LightningModule):
    """``trainer.test(EvaluationRun(...))``: evaluates a split and writes ``metrics.json``."""

    def __init__(
        self,
        generator: GlobalDiffModule,
        evaluator: EvaluatorModule,
        recordings: list[dict[str, Any]],
        out_path: str | Path,
        seed: int = 0,
        steps: int | None = None,
        precision: str = "32",
        mean_speed: np.ndarray | None = None,
        face_model_path: str | None = None,
    ) -> None:
        super().__init__()
        self.generator, self.evaluator = generator.eval(), evaluator.eval()
        self.recordings, self.out_path = recordings, Path(out_path)
        self.seed, self.steps, self.precision = seed, steps, precision
        self.evaluation = _make_evaluation(generator, evaluator, mean_speed, face_model_path)
        self.results: dict[str, Any] = {}

    def test_dataloader(self) -> DataLoader:
        indices = list(range(len(self.recordings)))
        return DataLoader(
            indices,
            batch_size=1,
            sampler=_StridedRecordings(len(indices)),
            collate_fn=lambda items: items,
        )

    def test_step(self, batch: list[int], batch_idx: int) -> None:
        evaluate_recordings(
            self.generator,
            self.recordings,
            self.evaluation,
            batch,
            _mean_pose(self.generator),
            self.seed,
            self.steps,
            self.precision,
        )

    def on_test_epoch_end(self) -> None:
        self.results = self.evaluation.compute()
        if self.global_rank == 0:
            with atomic_output(self.out_path) as tmp:
                tmp.write_text(json.dumps(self.results, indent=2, sort_keys=True))
