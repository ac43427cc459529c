"""Evaluating a generator on whole recordings: the shared runner, the training callback, and the
LightningModule behind ``globaldiff-eval``.

Recordings are sharded over processes without padding (rank ``r`` takes recordings ``r, r + W,
...``), and every metric state is summed (or, for the intervals, gathered and sorted) across
processes, so ``trainer=ddp_sim`` prints exactly the numbers one process prints.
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
from ..evaluation import (
    MetricSettings,
    MotionEvaluation,
    evaluator_description,
    random_clip,
    resolve_mean_speed,
)
from ..utils import atomic_output
from .evaluator_module import EvaluatorModule, load_evaluator
from .globaldiff_module import GlobalDiffModule

__all__ = [
    "EvaluationCallback",
    "EvaluationRun",
    "GeneratorScorer",
    "evaluate_recordings",
    "evaluate_split",
    "load_evaluator",
    "mean_pose_frame",
]


def _rank_and_world() -> tuple[int, int]:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


def mean_pose_frame(motion_mean: torch.Tensor) -> torch.Tensor:
    """The training mean frame ``(333,)`` with orthonormal rotations: the mean-pose baseline."""
    from .globaldiff_module import orthonormalize_frames

    return orthonormalize_frames(motion_mean.detach().float().cpu()[None])[0]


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
        expressions = out["expressions"][0].cpu() if "expressions" in out else None
        predictions = {
            "model": (out["motion"][0].cpu(), representation, expressions),
            "random_clip": (random_clip(recordings, index, length), representation, None),
            "mean_pose": (mean_pose.expand(length, -1), representation, None),
        }
        waveform = load_audio(recording["wav"])
        evaluation.update(recording, representation, predictions, waveform=waveform, key=index)


class GeneratorScorer:
    """The one way a generator is scored on whole recordings, whoever asks: the evaluation after
    training, :class:`EvaluationCallback` and ``globaldiff-eval`` (:class:`EvaluationRun`).

    It fixes, once, what every evaluation of a run shares: the ``metrics`` settings, the FGD
    evaluator (and the part evaluators the settings name), and BeatAlign's per-joint normaliser
    (:func:`~globaldiff.evaluation.resolve_mean_speed`, with its source). The metrics
    (:class:`~globaldiff.evaluation.MotionEvaluation`: one set per source, the model and the
    baselines) are built once and reset for each evaluation.
    """

    def __init__(
        self,
        evaluator: EvaluatorModule | None,
        mean_speed: np.ndarray,
        settings: MetricSettings | None = None,
        mean_speed_source: str = "given",
    ) -> None:
        self.evaluator, self.mean_speed = evaluator, mean_speed
        self.settings = settings or MetricSettings()
        self.mean_speed_source = mean_speed_source
        self._built: dict[bool, MotionEvaluation] = {}

    @classmethod
    def for_data(
        cls, evaluator: EvaluatorModule | None, settings: MetricSettings, data, representation
    ) -> GeneratorScorer:
        """With the normaliser that ``settings.mean_speed`` gives for ``data`` (a data module), and
        the FGD network the settings name (``metrics.fgd_evaluator``: ``evaluator``, the project's,
        or EMAGE's file, also looked for in ``data``'s BEAT2 root)."""
        mean_speed, source = resolve_mean_speed(settings.mean_speed, data, representation)
        evaluator = settings.fgd_evaluator_for(evaluator, getattr(data, "root", None))
        return cls(evaluator, mean_speed, settings, source)

    def metrics(self, generator: GlobalDiffModule) -> MotionEvaluation:
        """The metrics for ``generator`` (with the face metrics when it has a face branch), reset."""
        with_face = generator.face is not None
        if with_face not in self._built:
            self._built[with_face] = self.settings.build(
                self.evaluator, self.mean_speed, with_face=with_face
            )
        evaluation = self._built[with_face]
        evaluation.reset()
        return evaluation

    def update(
        self,
        evaluation: MotionEvaluation,
        generator: GlobalDiffModule,
        recordings: list[dict[str, Any]],
        indices: list[int],
        seed: int = 0,
        steps: int | None = None,
        precision: str = "32",
    ) -> None:
        """Generate recordings ``indices`` and add them, with every baseline, to ``evaluation``."""
        evaluate_recordings(
            generator, recordings, evaluation, indices, mean_pose_frame(generator.motion_norm.mean),
            seed, steps, precision,
        )  # fmt: skip

    def score(
        self,
        generator: GlobalDiffModule,
        recordings: list[dict[str, Any]],
        seed: int = 0,
        steps: int | None = None,
        precision: str = "32",
        intervals: bool = True,
        indices: list[int] | None = None,
    ) -> dict[str, Any]:
        """Every metric of the model and its baselines over ``recordings`` (those of ``indices``
        in this process; all by default), with intervals when ``intervals``."""
        evaluation = self.metrics(generator)
        indices = list(range(len(recordings))) if indices is None else indices
        self.update(evaluation, generator, recordings, indices, seed, steps, precision)
        return evaluation.compute(intervals=intervals)

    def provenance(self) -> dict[str, Any]:
        """What the numbers were measured with, for ``results.json`` and ``metrics.json``: the
        evaluators and protocol, and the machine and code (:mod:`globaldiff.utils.machine`)."""
        from ..utils.machine import code_version, machine_info

        return {
            "machine": machine_info(),
            "code": code_version(),
            "evaluator_validation": getattr(self.evaluator, "validation_summary", None),
            "fgd_evaluator": evaluator_description(self.evaluator),
            "part_evaluators": dict(self.settings.part_evaluators),
            "protocol": self.settings.protocol,
            "mean_speed": self.mean_speed_source,
        }


def evaluate_split(
    generator: GlobalDiffModule,
    evaluator: EvaluatorModule | None,
    recordings: list[dict[str, Any]],
    mean_speed: np.ndarray,
    settings: MetricSettings | None = None,
    seed: int = 0,
    steps: int | None = None,
    precision: str = "32",
    intervals: bool = True,
) -> dict[str, Any]:
    """Every metric (with its interval) of the model and its baselines over whole ``recordings``,
    in this process alone (no Trainer, no process group): :meth:`GeneratorScorer.score`."""
    scorer = GeneratorScorer(evaluator, mean_speed, settings)
    return scorer.score(generator, recordings, seed, steps, precision, intervals)


class EvaluationCallback(L.Callback):
    """Every ``every_n_epochs`` validation epochs (and at test), evaluate whole sequences and log
    ``{split}/fgd``, ``{split}/beat_align``, ... so a ``ModelCheckpoint`` can monitor ``val/fgd``.

    ``metrics`` is the ``metrics`` config group (protocol, BeatAlign normaliser, face model); the
    normaliser is resolved once, from the trainer's data module. Intervals are not computed here
    (they are not scalars to log); the evaluation after training and ``globaldiff-eval`` give them.
    """

    def __init__(
        self,
        evaluator_ckpt_path: str | None,
        every_n_epochs: int = 5,
        max_sequences: int | None = None,
        steps: int | None = None,
        precision: str = "32",
        metrics: dict[str, Any] | None = None,
    ) -> None:
        self.settings = MetricSettings.from_config(metrics)
        if self.settings.fgd_evaluator == "emage":  # EMAGE's file measures FGD, found at first use
            evaluator_ckpt_path = None
        elif not evaluator_ckpt_path or not Path(evaluator_ckpt_path).is_file():
            raise FileNotFoundError(
                f"FGD evaluator checkpoint not found: {evaluator_ckpt_path!r}; train one with "
                "`globaldiff-train task=evaluator` and pass evaluator_ckpt_path=<run>/checkpoints/last.ckpt"
            )
        self.evaluator = load_evaluator(evaluator_ckpt_path)
        self.every_n_epochs, self.max_sequences = every_n_epochs, max_sequences
        self.steps, self.precision = steps, precision
        self.scorer: GeneratorScorer | None = None  # on first use: it needs the data module

    def _run(self, trainer: L.Trainer, module: GlobalDiffModule, split: str) -> None:
        datamodule = trainer.datamodule
        if self.scorer is None:
            self.scorer = GeneratorScorer.for_data(
                self.evaluator, self.settings, datamodule, module.representation
            )
        recordings = datamodule.recordings(split)[: self.max_sequences]
        rank, world = trainer.global_rank, trainer.world_size
        results = self.scorer.score(
            module, recordings, steps=self.steps, precision=self.precision, intervals=False,
            indices=list(range(rank, len(recordings), world)),
        )  # fmt: skip
        for key, value in results.items():
            if isinstance(value, int | float) and not isinstance(value, bool):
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
        scorer: GeneratorScorer,
        recordings: list[dict[str, Any]],
        out_path: str | Path,
        seed: int = 0,
        steps: int | None = None,
        precision: str = "32",
        extra: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.generator = generator.eval()
        self.scorer = scorer
        self.recordings, self.out_path = recordings, Path(out_path)
        self.seed, self.steps, self.precision = seed, steps, precision
        self.extra = dict(extra or {})
        self.evaluation = scorer.metrics(generator)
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
        self.scorer.update(
            self.evaluation, self.generator, self.recordings, batch, self.seed, self.steps,
            self.precision,
        )  # fmt: skip

    def on_test_epoch_end(self) -> None:
        self.results = {**self.evaluation.compute(), **self.extra}
        if self.global_rank == 0:
            with atomic_output(self.out_path) as tmp:
                tmp.write_text(json.dumps(self.results, indent=2, sort_keys=True))
