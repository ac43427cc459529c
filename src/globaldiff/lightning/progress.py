"""The training progress display (``callbacks.progress``, conf/callbacks/default.yaml).

On a terminal, Lightning's rich bar (:class:`TerminalProgressBar`); when the output is a file or a
pipe (``globaldiff-train ... > log 2>&1``, SLURM), where a bar redrawn in place never reaches the
log, a log line every ``every_n_steps`` optimizer steps or ``every_n_seconds`` (whichever comes
first), and one at the end of each validation (:class:`LogLineProgress`)::

    step 150/1000 (15%), epoch 3, train/loss 0.512, elapsed 1 min 2 s, 2.41 steps/s, ETA 5 min 52 s
    validation at step 150: val/loss 3.914, val/fgd 1.402 (took 4.2 s)

:func:`console_progress` picks one (``style=auto``) or the one asked for (``bar``, ``lines``).
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Mapping
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import RichProgressBar
from lightning.pytorch.callbacks.progress.progress_bar import ProgressBar

from ..utils.console import format_duration

log = logging.getLogger(__name__)

__all__ = [
    "LogLineProgress",
    "TerminalProgressBar",
    "console_progress",
    "evaluation_line",
    "training_line",
]


class TerminalProgressBar(RichProgressBar):
    """Lightning's rich bar, whose description reads ``Epoch 138`` when training is bounded by
    ``max_steps`` alone (``max_epochs=-1``), where Lightning's reads ``Epoch 138/-2``."""

    def _get_train_description(self, current_epoch: int) -> str:
        # Lightning's only hook for this text; it prints max_epochs - 1 whatever max_epochs is.
        max_epochs = self.trainer.max_epochs
        description = f"Epoch {current_epoch}"
        if max_epochs is not None and max_epochs > 0:
            description += f"/{max_epochs - 1}"
        # as Lightning does: padded to the validation text, so the bar does not jump
        return f"{description:{len(self.validation_description)}}"


def _metric_text(metrics: Mapping[str, Any]) -> list[str]:
    return [f"{name} {float(value):.4g}" for name, value in metrics.items()]


def training_line(
    step: int,
    total_steps: float,
    epoch: int,
    metrics: Mapping[str, Any],
    elapsed: float,
    steps_done: int,
) -> str:
    """The progress line at optimizer step ``step`` of ``total_steps`` (``inf``: unbounded),
    ``steps_done`` of them in the ``elapsed`` seconds of this process (a resumed run starts past
    0); ``metrics`` are the progress-bar metrics (``train/loss``)."""
    bounded = math.isfinite(total_steps) and total_steps > 0
    parts = [
        f"step {step}/{int(total_steps)} ({step / total_steps:.0%})" if bounded else f"step {step}"
    ]
    parts += [f"epoch {epoch}", *_metric_text(metrics), f"elapsed {format_duration(elapsed)}"]
    rate = steps_done / elapsed if elapsed > 0 else 0.0
    if rate > 0:
        parts.append(f"{rate:.3g} steps/s")
        if bounded:
            parts.append(f"ETA {format_duration(max(total_steps - step, 0) / rate)}")
    return ", ".join(parts)


def evaluation_line(stage: str, step: int, metrics: Mapping[str, Any], took: float) -> str:
    """The line at the end of a ``stage`` (``validation``, ``test``) run at optimizer step
    ``step``."""
    scores = ", ".join(_metric_text(metrics)) or "no metrics"
    return f"{stage} at step {step}: {scores} (took {format_duration(took)})"


class LogLineProgress(ProgressBar):
    """Training progress as log lines (module docstring), for output that is not a terminal.

    A :class:`~lightning.pytorch.callbacks.ProgressBar`, so the trainer adds no bar of its own;
    lines go through :mod:`logging`, so they reach Hydra's console and ``<run_dir>/*.log`` alike.
    ``every_n_steps`` / ``every_n_seconds`` ``None`` (or 0) leave that trigger out.
    """

    def __init__(self, every_n_steps: int | None = 50, every_n_seconds: float | None = 30.0):
        super().__init__()
        self.every_n_steps = int(every_n_steps or 0)
        self.every_n_seconds = float(every_n_seconds or 0.0)
        self._enabled = True
        self._started = self._last_time = self._evaluation_started = 0.0
        self._start_step = self._last_step = 0
        self._total_steps: float = math.inf

    def disable(self) -> None:
        self._enabled = False

    def enable(self) -> None:
        self._enabled = True

    def _active(self, trainer: L.Trainer) -> bool:
        return self._enabled and trainer.is_global_zero

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._started = self._last_time = time.perf_counter()
        self._start_step = self._last_step = trainer.global_step
        # max_steps, or max_epochs x batches per epoch; inf when neither bounds the run
        self._total_steps = float(trainer.estimated_stepping_batches)

    def _train_line(self, trainer: L.Trainer, pl_module: L.LightningModule) -> str:
        step, epoch = trainer.global_step, trainer.current_epoch
        if trainer.max_epochs and trainer.max_epochs > 0:  # past the last one once fit ends
            epoch = min(epoch, trainer.max_epochs - 1)
        metrics = {
            k: v for k, v in self.get_metrics(trainer, pl_module).items() if k.startswith("train")
        }
        return training_line(
            step, self._total_steps, epoch, metrics,
            time.perf_counter() - self._started, step - self._start_step,
        )  # fmt: skip

    def on_train_batch_end(
        self, trainer: L.Trainer, pl_module: L.LightningModule, outputs, batch, batch_idx: int
    ) -> None:
        step = trainer.global_step
        if not self._active(trainer) or step == self._last_step:  # accumulating, or logged
            return
        now = time.perf_counter()
        due_by_steps = self.every_n_steps > 0 and step % self.every_n_steps == 0
        due_by_time = self.every_n_seconds > 0 and now - self._last_time >= self.every_n_seconds
        if due_by_steps or due_by_time:
            log.info("%s", self._train_line(trainer, pl_module))
            self._last_step, self._last_time = step, now

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self._active(trainer) and trainer.global_step != self._last_step:
            log.info("%s", self._train_line(trainer, pl_module))

    def on_validation_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._evaluation_started = time.perf_counter()

    on_test_start = on_validation_start

    def _evaluation_line(self, trainer: L.Trainer, stage: str, prefix: str) -> str:
        # what the bar shows of this split, and what selects the checkpoints (val/fgd)
        keys = {k for k in trainer.progress_bar_metrics if k.startswith(prefix)}
        monitors = [getattr(c, "monitor", None) for c in trainer.callbacks]
        keys |= {m for m in monitors if isinstance(m, str) and m.startswith(prefix)}
        metrics = {
            k: trainer.callback_metrics[k] for k in sorted(keys) if k in trainer.callback_metrics
        }
        took = time.perf_counter() - self._evaluation_started
        return evaluation_line(stage, trainer.global_step, metrics, took)

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self._active(trainer) and not trainer.sanity_checking:
            log.info("%s", self._evaluation_line(trainer, "validation", "val/"))
            self._last_time = time.perf_counter()  # the validation counts as a line

    def on_test_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self._active(trainer):
            log.info("%s", self._evaluation_line(trainer, "test", "test/"))


def console_progress(
    style: str = "auto", every_n_steps: int | None = 50, every_n_seconds: float | None = 30.0
) -> ProgressBar:
    """The progress display of ``style``: ``bar`` (:class:`TerminalProgressBar`), ``lines``
    (:class:`LogLineProgress`) or ``auto``: the bar when standard output is a terminal, the lines
    otherwise."""
    if style not in ("auto", "bar", "lines"):
        raise ValueError(f"callbacks.progress.style must be auto, bar or lines, got {style!r}")
    if style == "auto":
        style = "bar" if sys.stdout.isatty() else "lines"
    if style == "bar":
        return TerminalProgressBar()
    return LogLineProgress(every_n_steps=every_n_steps, every_n_seconds=every_n_seconds)
