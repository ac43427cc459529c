"""``last.ckpt`` as the newest state of a run, not the state at the last validation.

Lightning's ``ModelCheckpoint(save_last=True)`` writes ``last.ckpt`` only when it checkpoints, i.e.
after a validation. The steps after the last validation are then never saved: a run with
``max_steps=13`` and validation every 10 steps ends with ``last.ckpt`` at step 10, and a user who
generates from it, or resumes from it, gets an older model than the one that was trained.
:class:`LastCheckpoint` also writes it every ``every_n_steps`` optimizer steps (so a killed run
loses at most that many) and when ``fit`` ends, by ``max_steps``, ``max_epochs`` or an early stop.
Where a ``ModelCheckpoint`` keeps ``last.ckpt`` (``save_last``), that callback is asked to write it,
so the file has one writer and keeps its name; otherwise this callback writes ``dirpath/filename``.
It goes through the trainer's checkpoint IO (:class:`~globaldiff.utils.checkpoint.AtomicCheckpointIO`
in this project: a temporary file renamed into place) and is called on every rank, as
``Trainer.save_checkpoint`` requires under DDP; rank 0 writes it.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L

__all__ = ["LastCheckpoint"]


class LastCheckpoint(L.Callback):
    """Write ``dirpath/filename`` every ``every_n_steps`` training steps (0: never in between) and
    at the end of ``fit``."""

    def __init__(self, dirpath: str | Path, every_n_steps: int = 100, filename: str = "last.ckpt"):
        if every_n_steps < 0:
            raise ValueError(f"every_n_steps must be >= 0, got {every_n_steps}")
        self.path = Path(dirpath) / filename
        self.every_n_steps = int(every_n_steps)
        self._saved_step: int | None = None

    def _save(self, trainer: L.Trainer) -> None:
        if trainer.fast_dev_run or trainer.sanity_checking:
            return
        # A ModelCheckpoint that keeps last.ckpt writes it itself, so that there is one writer of
        # the file (a second one makes Lightning version its name, last-v1.ckpt).
        keepers = [c for c in trainer.checkpoint_callbacks if getattr(c, "save_last", False)]
        for callback in keepers:
            callback._save_last_checkpoint(trainer, callback._monitor_candidates(trainer))
        if not keepers:
            trainer.save_checkpoint(self.path)
        self._saved_step = trainer.global_step

    def _saved_this_step(self, trainer: L.Trainer) -> bool:
        step = trainer.global_step
        return step == self._saved_step or any(
            getattr(c, "_last_global_step_saved", None) == step and getattr(c, "save_last", False)
            for c in trainer.checkpoint_callbacks
        )

    def on_train_batch_end(self, trainer: L.Trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if (
            self.every_n_steps
            and step % self.every_n_steps == 0
            and not self._saved_this_step(trainer)
        ):
            self._save(trainer)

    def on_train_end(self, trainer: L.Trainer, pl_module) -> None:
        # Unless last.ckpt already holds this very step (then it was written mid-loop, at the
        # step's validation, and a resume continues from it exactly).
        if not self._saved_this_step(trainer):
            self._save(trainer)
