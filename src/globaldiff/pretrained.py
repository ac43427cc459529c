"""Pretrained artefacts shared by many jobs: the L_m motion VAE and the FGD evaluator.

``vae_ckpt_path=auto`` and ``evaluator_ckpt_path=auto`` (the defaults) resolve to a checkpoint
under ``pretrain.dir`` keyed by everything that determines it (data selection, model config,
module settings, representation for the VAE, training length, seed). The first job that needs one
builds it (in a staging folder, renamed into place, under a file lock so parallel sweep jobs wait
rather than train it twice); every later job, sweep point and seed finds it. All ablation rows are
therefore scored by the same frozen evaluator. Building one runs the ``train_fn`` the caller gives
(:func:`globaldiff.training.train`), so this module depends on no entry point.

The part evaluators of per-part FGD (``metrics.part_evaluators``: ``body``, ``hands``) are the
evaluator stage with ``module.part`` set; their key is the main evaluator's plus ``part``, so the
main evaluator's key, and its cache, are unchanged by them.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict

from .catalog import DATA_NOT_LEARNT, GENERATOR_TASKS, PRETRAINED_TASKS, trained_model_name
from .config import compose_group
from .faults import TrainingDiverged
from .utils.console import stage
from .utils.io import atomic_directory, file_lock

log = logging.getLogger(__name__)

__all__ = [
    "key_digest",
    "pretrained_checkpoint",
    "pretrained_key",
    "resolve_auto_checkpoints",
    "resolve_part_evaluators",
    "resolve_spec",
    "shipped_checkpoint",
]


# The function that trains a composed config and returns its result (``last_ckpt`` among it).
TrainFn = Callable[[DictConfig], dict[str, Any]]


def _task_config(task: str) -> DictConfig:
    return compose_group("task", task)


def pretrained_key(cfg: DictConfig, task: str, part: str | None = None) -> dict:
    """What determines the ``task`` (``"vae"`` or ``"evaluator"``) checkpoint for ``cfg``;
    ``part`` (``"body"``, ``"hands"``) for a part evaluator."""
    if task not in PRETRAINED_TASKS:
        raise ValueError(f"{task!r} is not a pretrained stage: choose among {PRETRAINED_TASKS}")
    data = OmegaConf.to_container(cfg.data, resolve=True)
    data = {k: v for k, v in data.items() if k not in DATA_NOT_LEARNT}
    task_cfg = _task_config(task)
    overrides = task_cfg.get("data_overrides")
    overrides = OmegaConf.to_container(overrides, resolve=True) if overrides else {}
    key = {
        "task": task,
        "data": {**data, **overrides},
        "model": OmegaConf.to_container(cfg.model[task], resolve=True),
        "module": _module_key(OmegaConf.to_container(task_cfg.module, resolve=True)),
        "training": OmegaConf.to_container(cfg.pretrain[task], resolve=True),
        "seed": int(cfg.pretrain.seed),
    }
    if task == "vae":  # the evaluator reads local rotations whatever the representation
        key["representation"] = cfg.representation.kind
    if part not in (None, "all"):
        if task != "evaluator":
            raise ValueError(f"only the evaluator has parts, not the {task}")
        key["part"] = part
    return key


def _module_key(module: dict[str, Any]) -> dict[str, Any]:
    """The module settings in the key, with an AdamW optimizer written as ``lr`` and
    ``weight_decay`` beside the others: the form of the settings before the ``_partial_``
    optimizer configs, so the caches built then (and every figure scored with them) keep their
    keys. Any other optimizer, or a scheduler, enters the key as its config."""
    optimizer = module.get("optimizer")
    plain = {"_target_", "_partial_", "lr", "weight_decay"}
    if (
        isinstance(optimizer, dict)
        and optimizer.get("_target_") in ("torch.optim.AdamW", "torch.optim.adamw.AdamW")
        and set(optimizer) <= plain
        and module.get("scheduler") is None
    ):
        module = {k: v for k, v in module.items() if k not in ("optimizer", "scheduler")}
        module["lr"] = optimizer.get("lr")
        module["weight_decay"] = optimizer.get("weight_decay", 0.0)
    return module


def key_digest(cfg: DictConfig, task: str, part: str | None = None) -> tuple[str, str]:
    """``(name, digest)`` of the pretrained ``task`` (``part``) for ``cfg``: ``evaluator_hands``,
    ``78f4b8de60e4``; the cache folder is ``<name>-<digest>``."""
    key = pretrained_key(cfg, task, part)
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return (task if part in (None, "all") else f"{task}_{part}"), digest


def shipped_checkpoint(cfg: DictConfig, task: str, part: str | None = None) -> Path | None:
    """The ruler shipped in the package for this key (:mod:`globaldiff.rulers`), or ``None``."""
    from .rulers import shipped

    return shipped(*key_digest(cfg, task, part))


def warn_other_ruler(cfg: DictConfig, task: str, part: str | None, given: str) -> None:
    """Say so when a job trains or is given its own ``task`` where a shipped one exists."""
    found = shipped_checkpoint(cfg, task, part)
    if found is not None and Path(given).resolve() != found:
        name = key_digest(cfg, task, part)[0]
        log.warning(
            "the %s is %s, not the shipped one (%s): its numbers are on another ruler than the "
            "published figures of this corpus; use auto to compare with them", name, given, found,
        )  # fmt: skip


def pretrained_checkpoint(
    cfg: DictConfig,
    task: str,
    part: str | None = None,
    train_fn: TrainFn | None = None,
    use_shipped: bool = True,
) -> Path:
    """Find or build the ``task`` checkpoint for ``cfg`` (the ``part`` evaluator when given):
    the shipped weights of this key when there are some and ``use_shipped`` (the default
    synthetic corpus's rulers, :mod:`globaldiff.rulers`), else the cached ``last.ckpt``, built
    once by ``train_fn`` on the pretraining config."""
    from .rulers import shipped

    key = pretrained_key(cfg, task, part)
    name, digest = key_digest(cfg, task, part)
    found = shipped(name, digest) if use_shipped else None
    if found is not None:
        log.info("using the shipped %s %s", name, found)
        return found
    folder = Path(cfg.pretrain.dir) / f"{name}-{digest}"
    ckpt = folder / "checkpoints" / "last.ckpt"
    if ckpt.is_file():
        log.info("reusing the pretrained %s at %s", task, ckpt)
        return _checked_cache(ckpt, folder, name)
    with file_lock(Path(cfg.pretrain.dir) / f".{name}-{digest}.lock"):
        if ckpt.is_file():
            log.info("reusing the pretrained %s that another job built meanwhile: %s", name, ckpt)
            return _checked_cache(ckpt, folder, name)
        if train_fn is None:
            raise ValueError(
                f"the pretrained {name} is not cached at {folder}; pass train_fn "
                "(globaldiff.training.train) to build it"
            )
        with (
            stage(f"pretraining the {trained_model_name(task, part)} (once)"),
            atomic_directory(folder) as staging,
        ):
            log.info("pretraining the %s once for every job that shares it: %s", name, folder)
            sub = _pretraining_config(cfg, task, staging, part)
            try:
                result = train_fn(sub)
            except TrainingDiverged as fault:  # the staging folder is removed on the way out
                context = f"pretraining the {trained_model_name(task, part)}"
                raise fault.replace(checkpoint=None, context=context) from None
            if not result["last_ckpt"]:
                raise RuntimeError(f"pretraining the {name} wrote no checkpoint in {staging}")
            (staging / "key.json").write_text(json.dumps(key, indent=2, sort_keys=True))
    return ckpt


def _checked_cache(ckpt: Path, folder: Path, name: str) -> Path:
    """``ckpt`` if it is readable and its weights are finite; else one line with the fix. (A job
    that diverges while building it leaves nothing in the cache; this catches damage after, and
    caches written before divergences were caught.)"""
    from .faults import CheckpointUnreadable
    from .utils.checkpoint import check_checkpoint, nonfinite_tensors

    fix = f"delete {folder} and the next job rebuilds it"
    try:
        state = check_checkpoint(ckpt, f"the cached {name}")
    except CheckpointUnreadable as error:
        raise CheckpointUnreadable(ckpt, error.reason, fix) from None
    bad = nonfinite_tensors(state.get("state_dict") or {})
    if bad:
        shown = ", ".join(bad[:3]) + (f" and {len(bad) - 3} more" if len(bad) > 3 else "")
        raise CheckpointUnreadable(ckpt, f"its weights are not finite ({shown})", fix)
    return ckpt


def _pretraining_config(
    cfg: DictConfig, task: str, run_dir: Path, part: str | None = None
) -> DictConfig:
    """``cfg`` with the ``task`` stage (of ``part``), the settings of ``pretrain.job`` (one
    device, no test, ...), CSV logging, the default callbacks and ``pretrain.<task>``'s length."""
    job = cfg.pretrain.get("job")
    if job is None:
        raise ValueError(
            "the pretrain config has no 'job' node (the settings of every pretraining job): "
            "copy it from globaldiff/conf/pretrain/default.yaml into your config tree"
        )
    sub = cfg.copy()
    with open_dict(sub):
        sub.merge_with(job)
        sub.task = _task_config(task)
        if part not in (None, "all"):
            sub.task.module.part = part
        sub.run_dir = str(run_dir)
        sub.seed = int(cfg.pretrain.seed)
        sub.callbacks = compose_group("callbacks", "default")
        sub.logger = compose_group("logger", "csv")
        for name, value in cfg.pretrain[task].items():
            sub.trainer[name] = value
        steps, every = sub.trainer.get("max_steps", -1), sub.trainer.get("val_check_interval")
        if isinstance(every, int) and steps and steps > 0 and every > steps:
            sub.trainer.val_check_interval = int(steps)  # validate (and checkpoint) at least once
    return sub


def resolve_part_evaluators(cfg: DictConfig, train_fn: TrainFn | None = None) -> None:
    """Replace each ``auto`` of ``metrics.part_evaluators`` (``{part: checkpoint|auto}``) by the
    cached evaluator of that part for ``cfg``, building what is missing with ``train_fn``."""
    parts = (cfg.get("metrics") or {}).get("part_evaluators") or {}
    with open_dict(cfg):
        for part, spec in parts.items():
            cfg.metrics.part_evaluators[part] = resolve_spec(cfg, "evaluator", spec, part, train_fn)


def resolve_spec(
    cfg: DictConfig, task: str, spec: Any, part: str | None = None, train_fn: TrainFn | None = None
) -> str | None:
    """A checkpoint setting as a path: ``auto`` (the shipped ruler of this key, else the cached
    one, built if missing), ``train`` (the cached one even where a ruler ships, with a warning),
    a path (kept; a warning where a ruler ships), or ``None``/``null``."""
    if spec in (None, "", "null"):
        return None
    if spec == "auto":
        return str(pretrained_checkpoint(cfg, task, part, train_fn))
    if spec == "train":
        path = str(pretrained_checkpoint(cfg, task, part, train_fn, use_shipped=False))
    else:
        path = str(spec)
    warn_other_ruler(cfg, task, part, path)
    return path


def resolve_auto_checkpoints(cfg: DictConfig, train_fn: TrainFn | None = None) -> None:
    """Replace ``vae_ckpt_path=auto`` / ``evaluator_ckpt_path=auto`` in ``cfg`` by real paths
    (``null`` where the job does not need one), building what is missing with ``train_fn``."""
    needs_vae = cfg.task.name in GENERATOR_TASKS and float(cfg.loss.latent) > 0
    callbacks = cfg.get("callbacks") or {}
    scores = bool(cfg.task.get("evaluate_splits")) or "evaluation" in callbacks
    metrics = cfg.get("metrics") or {}
    if scores and metrics.get("fgd_evaluator", "project") == "emage":
        from .models.emage_evaluator import find_emage_evaluator, load_emage_encoder

        # Before training, not after it: a missing or wrong file stops the job at once.
        load_emage_encoder(
            find_emage_evaluator(metrics.get("emage_evaluator_path"), cfg.data.get("root"))
        )
    # EMAGE's released file measures FGD instead of the project's evaluator: none is built.
    needs_evaluator = (
        scores and (cfg.get("metrics") or {}).get("fgd_evaluator", "project") != "emage"
    )
    with open_dict(cfg):
        if cfg.get("vae_ckpt_path") in ("auto", "train"):
            cfg.vae_ckpt_path = (
                resolve_spec(cfg, "vae", cfg.vae_ckpt_path, train_fn=train_fn)
                if needs_vae
                else None
            )
        if cfg.get("evaluator_ckpt_path") in ("auto", "train"):
            cfg.evaluator_ckpt_path = (
                resolve_spec(cfg, "evaluator", cfg.evaluator_ckpt_path, train_fn=train_fn)
                if needs_evaluator
                else None
            )
    if scores:
        resolve_part_evaluators(cfg, train_fn)
