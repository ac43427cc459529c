"""Experiment trackers: wandb online when a key is configured and offline otherwise, one wandb run
per job, the resolved config logged to every tracker, and one continuous history across resumes.

``conf/logger/{csv,tensorboard,wandb,many,none}.yaml`` choose the loggers; :class:`CSVLogger`,
:class:`TensorBoardLogger` and :func:`wandb_logger` are the classes behind them. Each has
``resume_from(step)``, which :func:`prepare_resume` calls before anything is logged when training
resumes from a checkpoint at optimizer step ``step``:

- CSV: ``metrics.csv`` keeps the rows the killed run wrote below ``step`` (Lightning's logged step
  of the update that reached optimizer step ``s`` is ``s - 1``, so those are exactly the rows the
  checkpoint covers) and the resumed run appends after them: one continuous, monotone file. The
  killed run's rows past the checkpoint are dropped, since the resumed run logs those steps again.
  A fresh run (no resume) in a run directory that has a ``metrics.csv`` starts a new one and
  keeps the previous run's as ``metrics.1.csv`` (Lightning deletes it).
- TensorBoard: the resumed run writes a new event file into the same folder with
  ``purge_step=step``; TensorBoard then hides the older events at or past ``step``.
- wandb: the run id is kept in ``<run_dir>/wandb/run_id.json`` and the resumed job continues that
  run (``resume="allow"``). The steps between the checkpoint and the kill are logged twice
  (wandb's history is append-only), unless ``rewind=true`` asks an online server to rewind the
  run to the checkpoint (``resume_from``, a W&B preview feature).
"""

from __future__ import annotations

import csv
import json
import logging
import netrc
import os
from pathlib import Path
from typing import Any

from lightning.pytorch import loggers as pl_loggers
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from lightning.pytorch.loggers.logger import rank_zero_experiment
from lightning.pytorch.utilities import rank_zero_only

from .utils.io import atomic_output

log = logging.getLogger(__name__)

__all__ = [
    "CSVLogger",
    "TensorBoardLogger",
    "checkpoint_step",
    "finish_trackers",
    "log_config",
    "prepare_resume",
    "read_metrics_rows",
    "wandb_logger",
    "wandb_mode",
]


def checkpoint_step(path: str | Path) -> int:
    """The optimizer step a Lightning checkpoint was saved at."""
    import torch

    state = torch.load(path, map_location="cpu", weights_only=False, mmap=True)
    return int(state["global_step"])


def prepare_resume(loggers: list, step: int | None) -> None:
    """Tell each logger that training resumes from optimizer step ``step`` (``None``: a fresh run),
    before anything is logged, so that each continues its history instead of starting over."""
    for logger in loggers:
        resume = getattr(logger, "resume_from", None)
        if resume is not None:
            resume(step)
        elif step is not None:
            log.warning(
                "%s cannot continue a resumed run's history: its records past step %d may repeat",
                type(logger).__name__,
                step,
            )


def read_metrics_rows(path: str | Path) -> tuple[list[str], list[dict[str, str]]]:
    """The header and rows of a Lightning ``metrics.csv``. A last line without its newline (the
    writer was killed mid-row) is left out."""
    text = Path(path).read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(text.splitlines())
    rows = list(reader)
    return list(reader.fieldnames or []), rows


class _ContinuingWriter(ExperimentWriter):
    """Lightning's CSV writer, which keeps the rows of ``metrics.csv`` below ``resume_step`` and
    appends after them, and on a fresh run keeps a previous run's file under another name
    (Lightning's own deletes the file in both cases).

    Lightning's check warns "exists and is not empty. Previous log files ... will be deleted"
    whenever the log folder holds any file. Here the log folder is the run directory itself
    (``conf/logger/csv.yaml``: no name, no version), which Hydra has filled (``.hydra/``, the
    job's log) before training starts, so it warned on every fresh run while the only file it
    deletes is ``metrics.csv``. This check looks at ``metrics.csv`` alone."""

    def __init__(self, log_dir: str, resume_step: int | None) -> None:
        self._resume_step = resume_step
        super().__init__(log_dir)

    def _check_log_dir_exists(self) -> None:
        path = Path(self.metrics_file_path)
        if not path.is_file():
            return  # nothing to continue or replace
        if self._resume_step is None:  # a new history, beside the previous run's
            kept = _unused_name(path)
            path.rename(kept)
            log.warning(
                "a fresh run (no ckpt_path) in %s, which has a previous run's %s: kept as %s",
                path.parent, path.name, kept.name,
            )  # fmt: skip
            return
        header, rows = read_metrics_rows(path)
        kept = [row for row in rows if _row_step(row) < self._resume_step]
        with atomic_output(path) as tmp, tmp.open("w", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=header)
            writer.writeheader()
            writer.writerows(kept)
        # the header is known, so that new keys extend it rather than replacing it
        self.metrics_keys = sorted(header)
        log.info(
            "resuming %s at step %d: kept %d rows, dropped %d logged after the checkpoint",
            path,
            self._resume_step,
            len(kept),
            len(rows) - len(kept),
        )

    def _rewrite_with_new_header(self, fieldnames: list[str]) -> None:
        # Lightning rewrites the file in place when a new metric appears: a full disk or a kill
        # midway would leave a truncated history under the name a resume reads.
        path = Path(self.metrics_file_path)
        _, rows = read_metrics_rows(path)
        with atomic_output(path) as tmp, tmp.open("w", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=fieldnames)
            writer.writeheader()
            writer.writerows(rows)


def _unused_name(path: Path) -> Path:
    """``metrics.1.csv``, ``metrics.2.csv``, ...: the first such name beside ``path`` not taken."""
    number = 1
    while (kept := path.with_name(f"{path.stem}.{number}{path.suffix}")).exists():
        number += 1
    return kept


def _row_step(row: dict[str, str]) -> float:
    try:
        return float(row.get("step") or "nan")
    except ValueError:
        return float("nan")


class CSVLogger(pl_loggers.CSVLogger):
    """Lightning's ``CSVLogger`` with a history that survives a resume (see the module docstring).

    Rows reach the file as they are logged (``flush_logs_every_n_steps=1``, an append per logged
    step), so a ``kill -9`` loses none that the checkpoint covers: the row of the step a checkpoint
    is saved at is logged just after the save (Lightning logs a step after its callbacks' batch
    end), and Lightning's default flush, every 100 logged steps, would lose it and the rows before.
    """

    _resume_step: int | None = None

    def __init__(self, *args: Any, flush_logs_every_n_steps: int = 1, **kwargs: Any) -> None:
        super().__init__(*args, flush_logs_every_n_steps=flush_logs_every_n_steps, **kwargs)

    def resume_from(self, step: int | None) -> None:
        if self._experiment is not None:
            raise RuntimeError("resume_from must be called before the first metrics are logged")
        self._resume_step = step

    @property
    @rank_zero_experiment
    def experiment(self) -> ExperimentWriter:
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = _ContinuingWriter(self.log_dir, self._resume_step)
        return self._experiment

    def after_save_checkpoint(self, checkpoint_callback) -> None:
        self.save()


class TensorBoardLogger(pl_loggers.TensorBoardLogger):
    """Lightning's ``TensorBoardLogger``; a resumed run writes into the same event folder with
    ``purge_step`` at the checkpoint, so TensorBoard shows one monotone curve per tag. Events are
    flushed as they are logged (as the CSV rows are), not every 120 s, so a kill loses none that
    the checkpoint covers."""

    def log_metrics(self, metrics: dict[str, Any], step: int | None = None) -> None:
        super().log_metrics(metrics, step)
        if rank_zero_only.rank == 0 and self._experiment is not None:
            self._experiment.flush()

    def resume_from(self, step: int | None) -> None:
        if self._experiment is not None:
            raise RuntimeError("resume_from must be called before the first metrics are logged")
        if step is None:
            self._kwargs.pop("purge_step", None)
        else:
            self._kwargs["purge_step"] = int(step)


def _has_wandb_key() -> bool:
    if os.environ.get("WANDB_API_KEY"):
        return True
    try:  # `wandb login` stores the key in ~/.netrc
        return netrc.netrc().authenticators("api.wandb.ai") is not None
    except (FileNotFoundError, netrc.NetrcParseError, OSError):
        return False


def wandb_mode(mode: str = "auto") -> str:
    """``auto`` -> ``online`` with an API key, else ``offline``; ``WANDB_MODE`` wins if set."""
    if os.environ.get("WANDB_MODE"):
        return os.environ["WANDB_MODE"]
    if mode != "auto":
        return mode
    return "online" if _has_wandb_key() else "offline"


def wandb_logger(save_dir: str, mode: str = "auto", rewind: bool = False, **kwargs: Any):
    """A Lightning ``WandbLogger`` writing under ``save_dir`` (the job's run directory).

    Its run id is kept in ``<save_dir>/wandb/run_id.json``; a job that resumes from a checkpoint
    continues that run. ``rewind=True`` (online only; W&B's rewind is a preview feature that the
    account must have) rewinds the run to the checkpoint instead of appending after the kill.

    wandb's own cache, config and artefact folders go there too unless ``WANDB_*_DIR`` are set, so
    nothing is written to ``~/.cache``. Offline runs land in ``<save_dir>/wandb/offline-run-*``;
    upload them later with ``wandb sync <save_dir>/wandb/offline-run-*``.
    """
    resolved = wandb_mode(mode)
    root = Path(save_dir)
    root.mkdir(parents=True, exist_ok=True)
    # WandbLogger's save_dir wins over WANDB_DIR anyway; the other folders keep a user's setting.
    os.environ["WANDB_DIR"] = str(root.resolve())
    for key, sub in (
        ("WANDB_CACHE_DIR", "wandb/.cache"),
        ("WANDB_CONFIG_DIR", "wandb/.config"),
        ("WANDB_DATA_DIR", "wandb/.data"),
    ):
        os.environ.setdefault(key, str((root / sub).resolve()))
    if resolved == "offline":
        log.info("wandb is offline (no API key): runs are written to %s/wandb", root)

    return _ResumableWandbLogger(
        save_dir=str(root), offline=resolved == "offline", mode=resolved, rewind=rewind, **kwargs
    )


class _ResumableWandbLogger(pl_loggers.WandbLogger):
    """``WandbLogger`` that keeps its run id in ``<save_dir>/wandb/run_id.json``, so that a
    resumed job continues the same run; with ``rewind`` (online only) it asks the server to
    rewind that run to the checkpoint."""

    def __init__(self, save_dir: str, mode: str, rewind: bool = False, **kwargs: Any) -> None:
        super().__init__(save_dir=save_dir, mode=mode, **kwargs)
        self._root = Path(save_dir)
        self._online = mode == "online"
        self._rewind = bool(rewind)

    def resume_from(self, step: int | None) -> None:
        if self._experiment is not None:
            raise RuntimeError("resume_from must be called before the first metrics are logged")
        record = _read_run_record(self._root)
        if step is None or record is None or self._wandb_init.get("id"):
            return  # a fresh run, or a run id the user chose: wandb's own behaviour
        self._id = self._wandb_init["id"] = record["id"]
        wandb_step = record.get("checkpoints", {}).get(str(step))
        if self._rewind and self._online and wandb_step is not None:
            self._wandb_init.pop("resume", None)  # wandb: resume and resume_from exclude
            self._wandb_init["resume_from"] = f"{record['id']}?_step={wandb_step}"
            log.info("wandb: rewinding run %s to its step %d", record["id"], wandb_step)
        else:
            self._wandb_init["resume"] = "allow"
            log.info("wandb: continuing run %s", record["id"])

    @property
    @rank_zero_experiment
    def experiment(self):
        fresh = self._experiment is None
        run = super().experiment
        if fresh and getattr(run, "id", None):
            _write_run_record(self._root, {"id": run.id, **_kept_checkpoints(self._root, run.id)})
        return run

    def after_save_checkpoint(self, checkpoint_callback) -> None:
        from lightning.pytorch.callbacks import ModelCheckpoint

        if isinstance(checkpoint_callback, ModelCheckpoint):  # log_model reads its top-k state
            super().after_save_checkpoint(checkpoint_callback)
        run = self._experiment
        step = getattr(checkpoint_callback, "_last_global_step_saved", None)
        if run is None or step is None or not getattr(run, "id", None):
            return
        # wandb's own step at this checkpoint: where a rewind to it starts again
        record = {"id": run.id, **_kept_checkpoints(self._root, run.id)}
        record.setdefault("checkpoints", {})[str(step)] = int(run.step)
        _write_run_record(self._root, record)


def _run_record_path(root: Path) -> Path:
    return root / "wandb" / "run_id.json"


def _read_run_record(root: Path) -> dict[str, Any] | None:
    path = _run_record_path(root)
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError:
        log.warning("%s is not valid JSON: the resumed job starts a new wandb run", path)
        return None
    return record if isinstance(record, dict) and record.get("id") else None


def _kept_checkpoints(root: Path, run_id: str) -> dict[str, Any]:
    record = _read_run_record(root)
    if record is None or record["id"] != run_id:
        return {}
    return {"checkpoints": dict(record.get("checkpoints") or {})}


@rank_zero_only
def _write_run_record(root: Path, record: dict[str, Any]) -> None:
    with atomic_output(_run_record_path(root)) as tmp:
        tmp.write_text(json.dumps(record, indent=2, sort_keys=True))


def log_config(loggers: list, config: dict[str, Any]) -> None:
    """Log the resolved config as hyper-parameters to every tracker (flattened where needed)."""
    for logger in loggers:
        try:
            logger.log_hyperparams(config)
        except (
            Exception
        ) as error:  # a tracker that cannot take nested values must not stop training
            log.warning("could not log the config to %s: %s", type(logger).__name__, error)


def finish_trackers(loggers: list) -> None:
    """End this job's tracker runs, so the next job of a multirun gets its own wandb run."""
    for logger in loggers:
        logger.finalize("success")
    try:
        import wandb
    except ImportError:
        return
    if wandb.run is not None:
        wandb.finish()
