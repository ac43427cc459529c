"""The faults a run can meet, each as one exception with one line of message and an exit status.

docs/faults.md lists every fault with what the user sees and what is kept; the entry points
(``globaldiff-train``, ``-eval``, ``-generate``) print the message as one line and exit with
:func:`exit_status` of the error. The statuses:

- 2: an input to fix (a bad path, an unreadable checkpoint, a run folder in use): the command
  line or the files must change;
- 3: the training diverged (a loss term that is not finite): the config must change;
- 4: a write failed (disk full, no permission, a read-only folder): the machine must change;
- 128 + the signal number (130 for SIGINT, 143 for SIGTERM): stopped by a signal, after saving.
"""

from __future__ import annotations

import errno
from pathlib import Path

__all__ = [
    "CheckpointUnreadable",
    "Fault",
    "RunFolderBusy",
    "TrainingDiverged",
    "WriteFailed",
    "exit_status",
    "write_failure",
]


class Fault(Exception):
    """A fault with a one-line message and the exit status its command ends with."""

    exit_status = 1


class CheckpointUnreadable(Fault, ValueError):
    """A checkpoint file that cannot be read: truncated, not a zip archive, a Git LFS pointer, a
    pickle that does not load, or weights that are not finite."""

    exit_status = 2

    def __init__(self, path: str | Path, reason: str, fix: str | None = None):
        self.path, self.reason = Path(path), reason
        message = f"{path} is unreadable: {reason}"
        super().__init__(f"{message}; {fix}" if fix else message)


class RunFolderBusy(Fault, ValueError):
    """Another job is training in the same run folder."""

    exit_status = 2


class TrainingDiverged(Fault, RuntimeError):
    """A training loss term (or a weight about to be saved) that is not finite.

    ``step``: the optimizer step of the first non-finite loss (the ``step`` column of
    ``metrics.csv``); ``terms``: the loss terms that were not finite (or the weights, named
    ``weights:<name>``); ``checkpoint``: the newest readable checkpoint of the run, or ``None``.
    """

    exit_status = 3

    def __init__(
        self,
        step: int,
        terms: list[str],
        checkpoint: str | None = None,
        context: str | None = None,
    ):
        self.step, self.terms, self.checkpoint = int(step), list(terms), checkpoint
        self.context = context
        super().__init__(self._message())

    def _message(self) -> str:
        if self.context:  # a pretraining job: its staging folder, checkpoints and all, is gone
            kept = "nothing was written into the shared cache"
        elif self.checkpoint:
            kept = f"the last finite checkpoint is {self.checkpoint}"
        else:
            kept = "no checkpoint was written before it"
        shown = ", ".join(self.terms[:8]) + (" ..." if len(self.terms) > 8 else "")
        where = f"{self.context}: " if self.context else ""
        return (
            f"{where}training diverged at step {self.step}: not finite: {shown}; {kept}. Lower "
            "the learning rate (task.module.optimizer.lr) or check the data, then rerun"
        )

    def record(self) -> dict:
        """What ``finished.json`` and ``results.json`` keep of it."""
        return {"step": self.step, "terms": self.terms, "checkpoint": self.checkpoint}

    def replace(self, **changes) -> TrainingDiverged:
        """The same fault with other ``checkpoint`` / ``context``."""
        values = {**self.record(), "context": self.context, **changes}
        return TrainingDiverged(**values)


class WriteFailed(Fault, OSError):
    """A file that could not be written (disk full, no permission, a read-only file system).

    The temporary file was removed; ``kept`` says which earlier file under that name is intact.
    """

    exit_status = 4

    def __init__(self, what: str, path: str | Path, error: OSError, kept: str | None = None):
        self.path, self.error = Path(path), error
        reason = error.strerror or str(error)
        code = f"[Errno {error.errno}] " if error.errno is not None else ""
        kept = kept or f"nothing was written under {Path(path).name}"
        super().__init__(f"could not write {what} {path}: {code}{reason}; {kept}")
        self.errno = error.errno


# The errors of a write that the machine, not the code, must fix.
WRITE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM)


def write_failure(error: BaseException, what: str = "the file") -> WriteFailed | None:
    """``error`` as a :class:`WriteFailed` when it is a write the machine refused (disk full, no
    permission, a read-only file system); ``None`` otherwise."""
    # The first failure is the one to report: a full disk that stopped a checkpoint save also
    # fails the loggers' last flush on the way out, which then raises from within it.
    chain, seen = [], set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        chain.append(error)
        error = error.__cause__ or error.__context__
    for candidate in chain:
        if isinstance(candidate, WriteFailed):
            return candidate
    for candidate in reversed(chain):
        if isinstance(candidate, OSError) and candidate.errno in WRITE_ERRNOS:
            return WriteFailed(what, candidate.filename or "?", candidate)
    return None


def exit_status(error: BaseException) -> int:
    """The exit status an entry point ends with for ``error``."""
    if isinstance(error, Fault):
        return error.exit_status
    if isinstance(error, FileNotFoundError | ValueError):
        return 2
    return 1
