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

With ``save_on_signal`` it also writes ``last.ckpt`` when one of those signals arrives, at the
end of the training step in progress (the model is mid-update when the signal comes), and then:
- ``USR2`` (what submitit and the ``hydra/launcher=slurm`` config send before a timeout or a
  preemption) is handed on: to the handler that was there before (submitit's, which requeues the
  job), or, if there was none, to the signal's default action. submitit's own handler saves
  nothing, so without this the requeued job would lose every step since the last periodic save;
- ``TERM`` (what schedulers, ``kill`` and ``docker stop`` send) and ``INT`` (Ctrl+C) end the run
  with status 128 + the signal's number (143, 130) and one line naming the saved step. Without
  this, Lightning 2.6 stops on SIGTERM with status 0 and on Ctrl+C with status 1, saving neither:
  the steps since the last periodic save are lost. A second Ctrl+C stops at once, unsaved.
The handlers are installed when training starts (after Lightning's own SIGTERM handler, which they
replace for the length of ``fit``) and put back when it ends. Under DDP the ranks agree on the step
to save at (one boolean all-reduce per step), since ``Trainer.save_checkpoint`` must be called on
all of them.
"""

from __future__ import annotations

import logging
import signal
import threading
from pathlib import Path

import lightning as L

log = logging.getLogger(__name__)

__all__ = ["LastCheckpoint"]


class LastCheckpoint(L.Callback):
    """Write ``dirpath/filename`` every ``every_n_steps`` training steps (0: never in between) and
    at the end of ``fit``."""

    def __init__(
        self,
        dirpath: str | Path,
        every_n_steps: int = 100,
        filename: str = "last.ckpt",
        save_on_signal: str | list[str] | None = None,
    ):
        if every_n_steps < 0:
            raise ValueError(f"every_n_steps must be >= 0, got {every_n_steps}")
        self.path = Path(dirpath) / filename
        self.every_n_steps = int(every_n_steps)
        self._saved_step: int | None = None
        names = [save_on_signal] if isinstance(save_on_signal, str) else list(save_on_signal or [])
        self.signals = []
        for given in names:
            name = str(given).upper()
            found = getattr(signal, name if name.startswith("SIG") else f"SIG{name}", None)
            if not isinstance(found, signal.Signals):
                raise ValueError(
                    f"save_on_signal: no signal named {given!r} (e.g. USR2, TERM, INT)"
                )
            self.signals.append(found)
        self._received: int | None = None
        self._previous_handlers: dict[signal.Signals, object] = {}
        self._handing_on = False

    # Stops the run (status 128 + signum) after the save rather than handing the signal on.
    STOPPING_SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def on_train_start(self, trainer: L.Trainer, pl_module) -> None:
        if not self.signals:
            return
        if threading.current_thread() is not threading.main_thread():
            names = ", ".join(s.name for s in self.signals)
            log.warning("not in the main thread: %s will not save last.ckpt", names)
            return
        for signum in self.signals:
            if signal.getsignal(signum) is signal.SIG_IGN:
                continue  # ignored by whoever started us (a background job's SIGINT): kept so
            self._previous_handlers[signum] = signal.signal(signum, self._on_signal)

    def teardown(self, trainer: L.Trainer, pl_module, stage: str) -> None:
        if stage == "fit":
            self._restore_handlers()

    def _restore_handlers(self) -> None:
        for signum, previous in self._previous_handlers.items():
            if signal.getsignal(signum) == self._on_signal:  # not replaced by someone since
                signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        self._previous_handlers = {}

    def _on_signal(self, signum: int, frame) -> None:
        if signum == signal.SIGINT and self._received == signum:
            raise KeyboardInterrupt  # a second Ctrl+C: stop now, unsaved
        # Only a flag: the model is mid-update here; the step's end saves it whole.
        self._received = signum
        if signum in self.STOPPING_SIGNALS:
            log.warning(
                "%s: saving last.ckpt at the end of this step, then stopping%s",
                signal.Signals(signum).name,
                " (Ctrl+C again: stop now, unsaved)" if signum == signal.SIGINT else "",
            )

    def _signal_received(self, trainer: L.Trainer) -> bool:
        received = self._received is not None
        if trainer.world_size > 1:
            received = trainer.strategy.reduce_boolean_decision(received, all=False)
        return received

    def _hand_on(self, trainer: L.Trainer) -> None:
        signum = self._received if self._received is not None else self.signals[0]
        signum = signal.Signals(signum)
        previous = self._previous_handlers.get(signum)
        self._restore_handlers()
        self._received = None
        self._handing_on = False
        log.info("%s: saved %s at step %d", signum.name, self.path, trainer.global_step)
        if signum in self.STOPPING_SIGNALS:
            log.error(
                "stopped by %s after saving %s at step %d: resume with ckpt_path=last",
                signum.name, self.path, trainer.global_step,
            )  # fmt: skip
            raise SystemExit(128 + int(signum))
        if callable(previous):
            previous(signum, None)  # submitit: requeue and exit
        elif previous in (signal.SIG_DFL, None):
            signal.raise_signal(signum)  # what the signal would have done: end the process

    def _save(self, trainer: L.Trainer) -> None:
        if trainer.fast_dev_run or trainer.sanity_checking:
            return
        # A ModelCheckpoint that keeps last.ckpt writes it itself, so that there is one writer of
        # the file (a second one makes Lightning version its name, last-v1.ckpt).
        self._saved_step = trainer.global_step
        keepers = [c for c in trainer.checkpoint_callbacks if getattr(c, "save_last", False)]
        for callback in keepers:
            # ModelCheckpoint skips a validation's top-k save at a step it has already saved: a
            # periodic last.ckpt at a validation step must not stop that step from being "best".
            saved_before = callback._last_global_step_saved
            callback._save_last_checkpoint(trainer, callback._monitor_candidates(trainer))
            callback._last_global_step_saved = saved_before
        if not keepers:
            trainer.save_checkpoint(self.path)
            if trainer.is_global_zero:  # as ModelCheckpoint does: loggers flush what it covers
                for logger in trainer.loggers:
                    logger.after_save_checkpoint(self)

    def _saved_this_step(self, trainer: L.Trainer) -> bool:
        step = trainer.global_step
        return step == self._saved_step or any(
            getattr(c, "_last_global_step_saved", None) == step and getattr(c, "save_last", False)
            for c in trainer.checkpoint_callbacks
        )

    @property
    def _last_global_step_saved(self) -> int | None:
        # what loggers' after_save_checkpoint read (wandb's run record), as on a ModelCheckpoint
        return self._saved_step

    def on_train_batch_end(self, trainer: L.Trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if self.signals and not self._handing_on and self._signal_received(trainer):
            if not self._saved_this_step(trainer):
                self._save(trainer)
            # Handed on when the next step starts (or fit ends): Lightning logs this step's
            # metrics after this hook, and they belong to the history the checkpoint covers.
            self._handing_on = True
            return
        if (
            self.every_n_steps
            and step % self.every_n_steps == 0
            and not self._saved_this_step(trainer)
        ):
            self._save(trainer)

    def on_train_batch_start(self, trainer: L.Trainer, pl_module, batch, batch_idx) -> None:
        if self._handing_on:
            self._hand_on(trainer)

    def on_train_end(self, trainer: L.Trainer, pl_module) -> None:
        if self._handing_on:
            self._hand_on(trainer)
            return
        # Unless last.ckpt already holds this very step (then it was written mid-loop, at the
        # step's validation, and a resume continues from it exactly).
        if not self._saved_this_step(trainer):
            self._save(trainer)
