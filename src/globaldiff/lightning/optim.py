"""Optimizers and learning-rate schedules from ``_partial_`` configs, for every LightningModule.

The config names a class or function and its settings; Hydra gives the module a partial::

    optimizer:
      _target_: torch.optim.AdamW
      _partial_: true
      lr: 2.0e-4
      weight_decay: 0.0
    scheduler:                       # null: a constant learning rate
      _target_: globaldiff.lightning.optim.linear_warmup
      _partial_: true
      warmup_steps: 100

A module stores the *config* (:func:`as_config`) in its hyper-parameters, never the partial, so a
checkpoint holds plain data, reloads without unpickling code, and shows in ``hparams.yaml`` what
it was trained with. Checkpoints from before these configs stored ``lr``, ``weight_decay``,
``optimizer`` (``"adamw"`` / ``"adam"``) and ``warmup_steps``; :func:`upgrade_legacy` turns those
into the same configs.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import torch

__all__ = [
    "LEGACY_OPTIMIZERS",
    "adamw",
    "as_config",
    "configured_optimizers",
    "instantiate_partial",
    "linear_warmup",
    "upgrade_legacy",
    "warmup_config",
]

log = logging.getLogger(__name__)

# The optimizer names of checkpoints before the _partial_ configs.
LEGACY_OPTIMIZERS = {"adamw": "torch.optim.AdamW", "adam": "torch.optim.Adam"}
_LEGACY_KEYS = ("lr", "weight_decay", "optimizer", "warmup_steps")


def linear_warmup(optimizer: torch.optim.Optimizer, warmup_steps: int = 100):
    """The learning rate rises linearly over ``warmup_steps`` optimizer steps, then stays
    constant (the quickstart's schedule); 0 or 1 is constant from the start."""
    warmup = max(1, int(warmup_steps))
    return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: min(1.0, (step + 1) / warmup))


def adamw(lr: float, weight_decay: float = 0.0) -> dict[str, Any]:
    """The config of ``torch.optim.AdamW(lr, weight_decay)``, the default of every module."""
    return {
        "_target_": "torch.optim.AdamW",
        "_partial_": True,
        "lr": lr,
        "weight_decay": weight_decay,
    }


def as_config(spec: Any, what: str) -> dict[str, Any] | None:
    """A ``_partial_`` config (dict) from what a module was given: ``None``, a config (a mapping
    with ``_target_``, as a reloaded checkpoint passes it), or a :func:`functools.partial` (what
    Hydra's ``instantiate`` makes of a ``_partial_: true`` node)."""
    if spec is None:
        return None
    if isinstance(spec, functools.partial):
        if spec.args:
            raise ValueError(f"{what}: give its settings by keyword, got positional {spec.args}")
        target = f"{spec.func.__module__}.{spec.func.__qualname__}"
        return {"_target_": target, "_partial_": True, **spec.keywords}
    if isinstance(spec, Mapping):
        config = {str(k): v for k, v in dict(spec).items()}
        if "_target_" not in config:
            raise ValueError(f"{what} config needs a _target_, got {sorted(config)}")
        return {**config, "_partial_": True}
    raise TypeError(
        f"{what} must be a _partial_ config (a mapping with _target_) or a functools.partial, "
        f"got {type(spec).__name__}"
    )


def instantiate_partial(config: Mapping[str, Any]) -> Callable[..., Any]:
    """The partial a stored config describes."""
    from hydra.utils import instantiate

    return instantiate(dict(config))


def warmup_config(warmup_steps: int) -> dict[str, Any]:
    """The config of :func:`linear_warmup` over ``warmup_steps``."""
    return {
        "_target_": "globaldiff.lightning.optim.linear_warmup",
        "_partial_": True,
        "warmup_steps": int(warmup_steps),
    }


def upgrade_legacy(
    legacy: dict[str, Any],
    optimizer: Any,
    scheduler: Any,
    default_optimizer: dict[str, Any],
    owner: str,
) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """The ``(optimizer, scheduler)`` configs of a module from its arguments: the new ones
    (configs or partials; ``optimizer=None`` is ``default_optimizer``), or the keyword arguments
    of checkpoints from before the ``_partial_`` configs (``lr``, ``weight_decay``, ``optimizer``
    as a name, ``warmup_steps``), which become the same configs. Any other keyword is refused."""
    unknown = sorted(set(legacy) - set(_LEGACY_KEYS))
    if unknown:
        raise TypeError(f"{owner} got unexpected keyword arguments {unknown}")
    legacy = dict(legacy)
    if isinstance(optimizer, str):  # the old optimizer name, as such checkpoints saved it
        legacy["optimizer"], optimizer = optimizer, None
    if {"lr", "weight_decay", "optimizer"} & set(legacy):
        if optimizer is not None:
            raise TypeError(
                f"{owner}: give optimizer= (a _partial_ config) or the old lr / weight_decay / "
                "optimizer name, not both"
            )
        optimizer = dict(default_optimizer)
        name = legacy.get("optimizer", "adamw")
        if name not in LEGACY_OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {tuple(LEGACY_OPTIMIZERS)}, got {name!r}")
        optimizer["_target_"] = LEGACY_OPTIMIZERS[name]
        for key in ("lr", "weight_decay"):
            if key in legacy:
                optimizer[key] = float(legacy[key])
    if "warmup_steps" in legacy:
        scheduler = warmup_config(legacy["warmup_steps"])
    optimizer = as_config(default_optimizer if optimizer is None else optimizer, "optimizer")
    return optimizer, as_config(scheduler, "scheduler")


def _fusable(optimizer: Mapping[str, Any], trainer: Any) -> Mapping[str, Any]:
    """``optimizer`` without ``fused`` where Lightning refuses it: under mixed precision it will
    not clip the gradients of an optimizer that unscales them itself (a fused one), even in bf16,
    which has no scaler. ``fused`` is only the kernel (the update is the same), so the run goes on
    with torch's default implementation and says so once."""
    if not optimizer.get("fused") or trainer is None:
        return optimizer
    mixed = str(getattr(trainer, "precision", "")).endswith("-mixed")
    if not (mixed and (getattr(trainer, "gradient_clip_val", None) or 0) > 0):
        return optimizer
    log.info(
        "%s: fused=false under %s with gradient clipping (Lightning does not clip a fused "
        "optimizer's gradients under mixed precision; the update is the same)",
        optimizer["_target_"], trainer.precision,
    )  # fmt: skip
    return {**optimizer, "fused": False}


def configured_optimizers(
    parameters: Iterable[torch.nn.Parameter],
    optimizer: Mapping[str, Any],
    scheduler: Mapping[str, Any] | None,
    trainer: Any = None,
) -> Any:
    """What ``configure_optimizers`` returns for the stored configs: the optimizer, with its
    scheduler stepped every optimizer step when there is one. ``trainer`` (the module's, if it
    has one) decides whether a ``fused`` optimizer can be fused (:func:`_fusable`)."""
    built = instantiate_partial(_fusable(optimizer, trainer))(parameters)
    if scheduler is None:
        return built
    return {
        "optimizer": built,
        "lr_scheduler": {"scheduler": instantiate_partial(scheduler)(built), "interval": "step"},
    }
