"""Checkpoints that are whole or absent, even when the process is killed mid-write.

Lightning's ``TorchCheckpointIO`` writes a checkpoint straight onto its final path, so a
``kill -9`` (or a preemption) during the write leaves a truncated ``last.ckpt`` that the next
``ckpt_path=last`` cannot load. :class:`AtomicCheckpointIO` writes to a temporary file beside it and
renames it into place (an atomic replace on POSIX file systems), so ``last.ckpt`` always holds the
previous or the new checkpoint. Temporary files orphaned by a killed writer are removed when the
next run writes into the same folder. ``conf/trainer/cpu.yaml`` (and so every trainer config)
installs it.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from lightning.pytorch.plugins.io import TorchCheckpointIO

from .io import atomic_output

log = logging.getLogger(__name__)

__all__ = ["AtomicCheckpointIO"]


class AtomicCheckpointIO(TorchCheckpointIO):
    def __init__(self) -> None:
        super().__init__()
        self._cleaned: set[Path] = set()

    def _clean_orphans(self, folder: Path) -> None:
        if folder in self._cleaned:
            return
        self._cleaned.add(folder)
        for orphan in folder.glob(".*.tmp.ckpt"):  # left by a writer killed mid-write
            log.info("removing the partial checkpoint %s of an interrupted run", orphan)
            orphan.unlink(missing_ok=True)

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: str | Path, storage_options: Any | None = None
    ) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._clean_orphans(path.parent)
        with atomic_output(path) as tmp:
            super().save_checkpoint(checkpoint, tmp, storage_options)
