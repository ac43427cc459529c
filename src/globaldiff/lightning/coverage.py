"""Which training windows each rank sees: evidence that a DDP job trains on all of the data.

``+callbacks.coverage._target_=globaldiff.lightning.coverage.TrainingCoverage`` makes every rank
write ``<run_dir>/coverage/rank{r}.json`` at the start of the first epoch: its rank, the world
size, its process id and the dataset indices its sampler yields. Their union must be every
window; a broken launch (one process believing it is one of two) covers only half.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import lightning as L

from ..utils.io import atomic_output

__all__ = ["TrainingCoverage"]


class TrainingCoverage(L.Callback):
    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.current_epoch != 0:
            return
        loader = trainer.train_dataloader
        sampler = getattr(loader, "sampler", None)
        indices = [int(i) for i in sampler] if sampler is not None else []
        record = {
            "rank": trainer.global_rank,
            "world_size": trainer.world_size,
            "pid": os.getpid(),
            "dataset_size": len(loader.dataset),
            "indices": indices,
        }
        path = Path(trainer.default_root_dir) / "coverage" / f"rank{trainer.global_rank}.json"
        with atomic_output(path) as tmp:
            tmp.write_text(json.dumps(record))
