"""Experiment trackers: wandb online when a key is configured and offline otherwise, one wandb run
per job, and the resolved config logged to every tracker.

``conf/logger/{csv,tensorboard,wandb,many,none}.yaml`` choose the loggers; :func:`wandb_logger` is
the factory behind ``logger=wandb``.
"""

from __future__ import annotations

import logging
import netrc
import os
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

__all__ = ["finish_trackers", "log_config", "wandb_logger", "wandb_mode"]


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


def wandb_logger(save_dir: str, mode: str = "auto", **kwargs: Any):
    """A Lightning ``WandbLogger`` writing under ``save_dir`` (the job's run directory).

    wandb's own cache, config and artefact folders go there too unless ``WANDB_*_DIR`` are set, so
    nothing is written to ``~/.cache``. Offline runs land in ``<save_dir>/wandb/offline-run-*``;
    upload them later with ``wandb sync <save_dir>/wandb/offline-run-*``.
    """
    from lightning.pytorch.loggers import WandbLogger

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
    return WandbLogger(save_dir=str(root), offline=resolved == "offline", mode=resolved, **kwargs)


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
