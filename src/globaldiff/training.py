"""Training every stage from a composed config: what ``globaldiff-train`` runs.

    from globaldiff.config import load_config
    from globaldiff.training import train
    result = train(load_config(["task=vae", "trainer.max_steps=20"]))

:func:`train` is a plain function of a composed config, so tests, notebooks and other tools call
it directly; :func:`build_module` instantiates the LightningModule of ``cfg.task``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from .catalog import DATA_NOT_LEARNT, GENERATOR_TASKS, trained_model_name
from .config import CONFIG_DIR, load_config
from .faults import TrainingDiverged
from .utils.console import stage

log = logging.getLogger(__name__)

__all__ = ["CONFIG_DIR", "GENERATOR_TASKS", "build_module", "load_config", "train"]


def build_module(cfg: DictConfig, audio_dim: int):
    """The LightningModule of ``cfg.task``: the class its ``task.module._target_`` names builds
    itself from the composed config (``from_config``: its networks from ``cfg.model``, its losses
    from ``cfg.loss``, ...); ``audio_dim`` is the audio encoder's feature width, which only the
    run knows. A new stage is a module class with ``from_config`` and a ``conf/task`` entry."""
    from hydra.utils import get_class

    target = cfg.task.module.get("_target_")
    if not target:
        raise ValueError(f"task {cfg.task.get('name')!r} has no module._target_ (conf/task)")
    module_class = get_class(target)
    if not hasattr(module_class, "from_config"):
        raise TypeError(
            f"{target} (task.module._target_) has no from_config(cfg, audio_dim) classmethod: "
            "give it one that builds the module from the composed config"
        )
    return module_class.from_config(cfg, audio_dim=audio_dim)


def _print_config(cfg: DictConfig) -> None:
    from rich.console import Console
    from rich.syntax import Syntax

    Console().print(Syntax(OmegaConf.to_yaml(cfg, resolve=False), "yaml", theme="ansi_dark"))


def _resume_path(cfg: DictConfig, run_dir: Path) -> str | None:
    """The checkpoint ``fit`` resumes from: ``ckpt_path`` as given (checked readable), or for
    ``ckpt_path=last`` the run's ``last.ckpt``, falling back to the newest readable checkpoint of
    its folder (``last-prev.ckpt``, the best one) when ``last.ckpt`` is damaged."""
    from .faults import CheckpointUnreadable
    from .utils.checkpoint import check_checkpoint, newest_readable

    ckpt_path = cfg.get("ckpt_path")
    if ckpt_path in (None, ""):
        return None
    if ckpt_path != "last":
        check_checkpoint(ckpt_path, "ckpt_path")
        return str(ckpt_path)
    folder = run_dir / "checkpoints"
    last = folder / "last.ckpt"
    if not folder.is_dir() or not any(folder.glob("*.ckpt")):
        log.info("ckpt_path=last but %s does not exist yet: starting fresh", last)
        return None
    found = newest_readable(folder)
    if found is None:
        raise CheckpointUnreadable(
            folder,
            "no checkpoint in it can be read (each one is named above)",
            f"delete {folder} to train this run from the start",
        )
    path, step = found
    if path != last:
        log.warning(
            "ckpt_path=last: %s cannot be read; resuming from %s (step %d) instead",
            last,
            path,
            step,
        )
    else:
        log.info("resuming from %s", last)
    return str(path)


@contextlib.contextmanager
def _run_folder(run_dir: Path) -> Iterator[None]:
    """Hold the run folder for this job (rank 0; its other ranks are part of the same job): a
    second job started in it meanwhile is refused at once, before it writes anything, and a folder
    that cannot be written to fails here, before any training."""
    from .distributed import rank_zero
    from .faults import WRITE_ERRNOS, RunFolderBusy, WriteFailed
    from .utils.io import file_lock

    if not rank_zero():
        yield
        return
    lock = run_dir / RUN_LOCK_FILE
    held = contextlib.ExitStack()
    # Only taking the lock is translated here: what the training itself raises (a checkpoint's
    # WriteFailed among others) passes through as it is.
    try:
        held.enter_context(file_lock(lock, wait=False))
    except BlockingIOError as error:
        holder = getattr(error, "holder", {}) or {}
        who = ", ".join(f"{k} {holder[k]}" for k in ("pid", "host", "since") if k in holder)
        raise RunFolderBusy(
            f"{run_dir} is in use by another job ({who or 'its lock is held'}): wait for it to "
            "end, or give this run another folder (hydra.run.dir=...)"
        ) from None
    except OSError as error:
        if error.errno not in WRITE_ERRNOS:
            raise
        raise WriteFailed("the run folder", error.filename or lock, error) from None
    with held:
        yield


RUN_LOCK_FILE = ".lock"  # held (flock) by the job training in a run folder


def train(cfg: DictConfig) -> dict[str, Any]:
    """Train the stage ``cfg.task`` and return its final metrics and checkpoint paths.

    ``vae_ckpt_path=auto`` / ``evaluator_ckpt_path=auto`` are resolved first (built once and
    shared, see :mod:`globaldiff.pretrained`). A generator task with ``task.evaluate_splits``
    evaluates those splits after training (rank 0, ``task.evaluate_checkpoint``: the best one by
    default) and writes ``results.json`` and ``results.md``; ``task.render_clip`` renders ground
    truth | generated to ``media/``.

    Returns ``{"metrics": {name: float}, "run_dir": str, "last_ckpt": str | None,
    "best_ckpt": str | None, "results": {split: {metric: float}}}``. Raises
    :class:`~globaldiff.faults.TrainingDiverged` (after writing a ``diverged`` record) when a loss
    term is not finite, and the other faults of :mod:`globaldiff.faults` (docs/faults.md).
    """
    run_dir = Path(cfg.run_dir)
    with _run_folder(run_dir):
        return _train(cfg, run_dir)


def _train(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    import lightning as L
    from hydra.utils import instantiate
    from lightning.pytorch.utilities.exceptions import SIGTERMException

    from .distributed import finish_job, rank_zero
    from .pretrained import resolve_auto_checkpoints
    from .tracking import checkpoint_step, finish_trackers, log_config, prepare_resume

    if cfg.get("print_config") and rank_zero():
        _print_config(cfg)
    fingerprint = _fingerprint(cfg)
    finished = _finished_result(cfg, run_dir, fingerprint)
    if finished is not None:
        return finished
    resolve_auto_checkpoints(cfg, train_fn=train)
    L.seed_everything(cfg.seed, workers=True)
    audio = instantiate(cfg.audio)
    data_overrides = dict(cfg.task.get("data_overrides") or {})
    data = instantiate(
        cfg.data, representation=cfg.representation.kind, audio=audio, **data_overrides
    )
    module = build_module(cfg, audio.dim)
    callbacks = [instantiate(c) for c in (cfg.get("callbacks") or {}).values() if c is not None]
    if not cfg.trainer.get("enable_progress_bar", True):
        # trainer.enable_progress_bar=false (debug=fast_dev_run, the tests) turns off
        # callbacks.progress too: Lightning refuses a progress bar callback with the flag off.
        from lightning.pytorch.callbacks import ProgressBar

        callbacks = [c for c in callbacks if not isinstance(c, ProgressBar)]
    from .lightning.nonfinite import NonFiniteGuard

    if not any(isinstance(c, NonFiniteGuard) for c in callbacks):  # on in every config
        callbacks.append(NonFiniteGuard())
    stopping = cfg.task.get("early_stopping")
    if stopping:  # the task trains to a plateau of its monitored validation metric
        from lightning.pytorch.callbacks import EarlyStopping

        callbacks.append(EarlyStopping(monitor=cfg.task.monitor, mode="min", **stopping))
    resume = _resume_path(cfg, run_dir)
    _record_job(run_dir, fingerprint, fresh=resume is None)
    loggers = [instantiate(c) for c in (cfg.get("logger") or {}).values() if c is not None]
    # Before anything is logged: continue the killed run's CSV, TensorBoard and wandb records.
    prepare_resume(loggers, checkpoint_step(resume) if resume else None)
    trainer = instantiate(
        cfg.trainer, callbacks=callbacks, logger=loggers or False, default_root_dir=str(run_dir)
    )
    resolved = OmegaConf.to_container(cfg, resolve=True)
    if trainer.global_rank == 0:
        log_config(loggers, {"config": resolved})
        from .utils.io import atomic_output

        with atomic_output(run_dir / "config_resolved.yaml") as tmp:
            tmp.write_text(OmegaConf.to_yaml(resolved))
    try:
        with stage(
            f"training the {trained_model_name(cfg.task.name, cfg.task.module.get('part'))}"
        ):
            trainer.fit(module, datamodule=data, ckpt_path=resume)
    except TrainingDiverged as fault:
        from .utils.checkpoint import newest_readable

        found = newest_readable(run_dir / "checkpoints")
        fault = fault.replace(checkpoint=str(found[0]) if found else None)
        if trainer.global_rank == 0:
            _write_diverged(cfg, fingerprint, run_dir, fault, int(trainer.world_size))
        finish_job()
        raise fault from None
    except SIGTERMException as error:  # Lightning's own SIGTERM stop exits 0 by default
        raise SystemExit(128 + signal.SIGTERM) from error
    checkpoints = [c for c in callbacks if isinstance(c, L.pytorch.callbacks.ModelCheckpoint)]
    best = next((c.best_model_path for c in checkpoints if c.monitor and c.best_model_path), None)
    last = next((c.last_model_path for c in checkpoints if c.last_model_path), None)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    if cfg.get("test"):  # the test split, once, with the checkpoint selected on validation
        with stage("testing on the test split"):
            trainer.test(module, datamodule=data, ckpt_path=best)
        metrics |= {
            k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("test/")
        }
    is_rank_zero = trainer.global_rank == 0
    # how it was trained, and by which process its records were written
    training = {
        "world_size": int(trainer.world_size),
        "num_nodes": int(trainer.num_nodes),
        "global_rank": int(trainer.global_rank),
        "pid": os.getpid(),
        "cluster_environment": type(
            getattr(trainer.strategy, "cluster_environment", None)
        ).__name__,
    }
    finish_job()  # the process group ends here; what follows runs on rank 0 alone
    results: dict[str, dict[str, float]] = {}
    # A generator stage that evaluates or renders after training (conf/task/quickstart.yaml).
    if is_rank_zero and (cfg.task.get("evaluate_splits") or cfg.task.get("render_clip")):
        generator = module
        scored = _scored_checkpoint(cfg, best, last)
        if scored:
            from .lightning import GlobalDiffModule

            generator = GlobalDiffModule.load_from_checkpoint(scored, map_location="cpu")
        generator = generator.cpu().eval()
        if cfg.task.get("evaluate_splits"):
            results = _evaluate_after_training(cfg, generator, data, run_dir, scored, training)
            for split, values in results.items():
                metrics |= {
                    f"{split}/{k}": float(v)
                    for k, v in values.items()
                    if isinstance(v, int | float) and not isinstance(v, bool)
                }
        if cfg.task.get("render_clip"):
            from .lightning.media import render_comparison

            split = "test" if "test" in data.cache.splits else "val"
            clip = run_dir / "media" / "clip.mp4"
            with stage("rendering the clip"):
                render_comparison(generator, data.recordings(split)[0], clip)
    result = {
        "metrics": metrics,
        "run_dir": str(run_dir),
        "last_ckpt": last,
        "best_ckpt": best,
        "results": results,
    }
    if is_rank_zero:
        finish_trackers(loggers)
        _write_finished(fingerprint, run_dir, result, training)
    return result


FINISHED_FILE = "finished.json"


def _scored_checkpoint(cfg: DictConfig, best: str | None, last: str | None) -> str | None:
    """The checkpoint the evaluation after training scores: ``task.evaluate_checkpoint`` is
    ``best`` (the monitored one, the default; the last where none was monitored) or ``last``
    (the model after every training step)."""
    choice = cfg.task.get("evaluate_checkpoint", "best")
    if choice not in ("best", "last"):
        raise ValueError(f"task.evaluate_checkpoint must be best or last, got {choice!r}")
    return (best or last) if choice == "best" else (last or best)


def _fingerprint(cfg: DictConfig) -> str:
    """The config a run was trained with, less what does not change what it trains."""
    import json

    values = OmegaConf.to_container(cfg, resolve=True)
    for key in ("ckpt_path", "print_config"):
        values.pop(key, None)
    return json.dumps(values, sort_keys=True, default=str)


def _finished_result(cfg: DictConfig, run_dir: Path, fingerprint: str) -> dict[str, Any] | None:
    """With ``ckpt_path=last``, the stored result of this run directory's job if it already
    finished with this very config (a rerun sweep skips its finished jobs); else ``None``, and a
    stale record is removed so that an unfinished retrain never passes for finished."""
    import json

    path = run_dir / FINISHED_FILE
    resumable = (run_dir / "checkpoints" / "last.ckpt").is_file()  # what ckpt_path=last resumes
    if cfg.get("ckpt_path") == "last" and path.is_file():
        try:
            record = json.loads(path.read_text())
        except json.JSONDecodeError:
            record = {}
        if record.get("config") == fingerprint and record.get("status") == "diverged":
            log.info(
                "%s diverged before with this config: not retrained (delete %s to try again)",
                run_dir,
                path.name,
            )
            raise TrainingDiverged(**record["diverged"])
        if record.get("config") == fingerprint and "result" in record:
            log.info(
                "%s finished before with this config: not retrained (delete %s to retrain)",
                run_dir,
                path.name,
            )
            return record["result"]
        if resumable:
            _check_same_model(run_dir, fingerprint, record.get("config"), path)
        log.info("%s was finished with another config: training resumes", run_dir)
    if cfg.get("ckpt_path") == "last" and resumable:
        job = run_dir / JOB_FILE
        if job.is_file():
            try:
                started = json.loads(job.read_text()).get("config")
            except json.JSONDecodeError:
                started = None
            _check_same_model(run_dir, fingerprint, started, job)
    from .distributed import rank_zero

    if rank_zero():
        path.unlink(missing_ok=True)
    return None


# What makes a run directory's checkpoint the model of one job. A rerun with ckpt_path=last may
# change anything else (a longer schedule, evaluation, logging, batch size) and resume it; a change
# here (another row, seed or corpus: e.g. a sweep rerun with other override lists, which numbers
# its jobs differently) would resume one config's weights as another's, so it is refused.
IDENTITY_KEYS = ("seed", "representation", "model", "loss", "data", "audio", "ablation")
TASK_IDENTITY_KEYS = ("name", "module", "data_overrides")
JOB_FILE = "job.json"  # the config a run directory's training started with (ckpt_path=last)


def _identity(fingerprint: str) -> dict[str, Any]:
    import json

    values = json.loads(fingerprint)
    identity = {key: values.get(key) for key in IDENTITY_KEYS}
    if isinstance(identity["data"], dict):
        identity["data"] = {k: v for k, v in identity["data"].items() if k not in DATA_NOT_LEARNT}
    task = values.get("task") or {}
    identity["task"] = {key: task.get(key) for key in TASK_IDENTITY_KEYS}
    return identity


def _changed(old: Any, new: Any, prefix: str = "") -> list[str]:
    """The dotted keys whose values differ between two nested dicts."""
    if isinstance(old, dict) and isinstance(new, dict):
        keys = sorted(set(old) | set(new))
        return [c for k in keys for c in _changed(old.get(k), new.get(k), f"{prefix}{k}.")]
    return [] if old == new else [prefix.rstrip(".")]


def _check_same_model(run_dir: Path, fingerprint: str, stored: str | None, source: Path) -> None:
    """Refuse to resume ``run_dir`` as this job when its training started with another model
    identity (:data:`IDENTITY_KEYS`) than ``fingerprint``'s."""
    if not stored:
        return
    changed = _changed(_identity(stored), _identity(fingerprint))
    if changed:
        shown = ", ".join(changed[:6]) + (
            f" and {len(changed) - 6} more" if len(changed) > 6 else ""
        )
        raise ValueError(
            f"{run_dir} holds the training of another config ({source.name} differs in {shown}): "
            "resuming it with ckpt_path=last would continue that model as this job. Rerun a sweep "
            "with the same override lists as before (Hydra numbers its jobs by them), give this "
            f"run another hydra.sweep.dir / hydra.run.dir, or delete {run_dir} to train it there"
        )


def _record_job(run_dir: Path, fingerprint: str, fresh: bool) -> None:
    """Write the config this run directory's training starts with (rank 0): on a fresh start;
    a resumed run keeps the record of the start it continues."""
    import json

    from .distributed import rank_zero
    from .utils.io import atomic_output

    path = run_dir / JOB_FILE
    if rank_zero() and (fresh or not path.is_file()):
        with atomic_output(path) as tmp:
            tmp.write_text(json.dumps({"config": fingerprint}))


def _write_finished(
    fingerprint: str, run_dir: Path, result: dict[str, Any], training: dict[str, Any]
) -> None:
    import json
    import time

    from .utils.io import atomic_output

    record = {
        "config": fingerprint,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "training": training,
        "result": result,
    }
    with atomic_output(run_dir / FINISHED_FILE) as tmp:
        tmp.write_text(json.dumps(record, indent=2, default=str))


def _write_diverged(
    cfg: DictConfig, fingerprint: str, run_dir: Path, fault: TrainingDiverged, world_size: int
) -> None:
    """The records of a diverged job: ``finished.json`` (a rerun with ``ckpt_path=last`` and this
    config stops at once, as it would diverge again) and, for a task that writes one,
    ``results.json`` with no scores, which ``globaldiff-report`` lists as diverged."""
    import json
    import time

    from .utils.io import atomic_output

    diverged = fault.record()
    record = {
        "config": fingerprint,
        "status": "diverged",
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "training": {"world_size": world_size, "pid": os.getpid()},
        "diverged": diverged,
    }
    with atomic_output(run_dir / FINISHED_FILE) as tmp:
        tmp.write_text(json.dumps(record, indent=2, default=str))
    if not cfg.task.get("evaluate_splits"):
        return
    ablation = cfg.get("ablation") or {}
    results = {
        "status": "diverged",
        "diverged": diverged,
        "task": cfg.task.name,
        "ablation": ablation.get("name"),
        "ablation_label": ablation.get("label"),
        "representation": cfg.representation.kind,
        "seed": int(cfg.seed),
        "overrides": _job_overrides(),
        "run_dir": str(run_dir),
        "splits": {},
    }
    with atomic_output(run_dir / "results.json") as tmp:
        tmp.write_text(json.dumps(results, indent=2, sort_keys=True))


def _evaluate_after_training(
    cfg: DictConfig,
    generator,
    data,
    run_dir: Path,
    checkpoint: str | None,
    training: dict[str, Any] | None = None,
) -> dict[str, dict[str, float]]:
    """Evaluate ``task.evaluate_splits`` with the ``metrics`` settings; write ``results.json`` and
    ``results.md``."""
    import json

    from .catalog import LOSS_TERM_NAMES
    from .evaluation import MetricSettings
    from .lightning.evaluation import GeneratorScorer, load_evaluator
    from .report import print_results, results_markdown
    from .utils.io import atomic_output

    settings = MetricSettings.from_config(cfg.get("metrics"))
    if not cfg.get("evaluator_ckpt_path") and settings.fgd_evaluator == "project":
        raise ValueError(
            "task.evaluate_splits needs the FGD evaluator: set evaluator_ckpt_path=auto (the "
            "default) or a checkpoint of globaldiff-train task=evaluator"
        )
    scorer = GeneratorScorer.for_data(
        load_evaluator(cfg.get("evaluator_ckpt_path")), settings, data, generator.representation,
    )  # fmt: skip
    results = {}
    for split in cfg.task.evaluate_splits:
        if split not in data.cache.splits:
            log.warning("no %s split in this data: not evaluated", split)
            continue
        with stage(f"evaluating {split}"):
            results[split] = scorer.score(generator, data.recordings(split), seed=cfg.seed)
        print_results({**results[split], "split": split})
    ablation = cfg.get("ablation") or {}
    record = {
        "task": cfg.task.name,
        "ablation": ablation.get("name"),
        "ablation_label": ablation.get("label"),
        "representation": cfg.representation.kind,
        "loss": {k: float(cfg.loss[k]) for k in LOSS_TERM_NAMES if k in cfg.loss},
        "seed": int(cfg.seed),
        "overrides": _job_overrides(),
        "run_dir": str(run_dir),
        "checkpoint": checkpoint,
        "training": training or {},
        "evaluator": cfg.get("evaluator_ckpt_path"),
        **scorer.provenance(),
        "splits": results,
    }
    with atomic_output(run_dir / "results.json") as tmp:
        tmp.write_text(json.dumps(record, indent=2, sort_keys=True))
    with atomic_output(run_dir / "results.md") as tmp:
        tmp.write_text("\n".join(results_markdown(v, split) for split, v in results.items()))
    return results


def _job_overrides() -> list[str]:
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return []
    try:
        return list(HydraConfig.get().overrides.task)
    except Exception:  # a config composed without its Hydra node (tests, notebooks)
        return []
