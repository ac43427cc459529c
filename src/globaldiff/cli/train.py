"""``globaldiff-train``: the Hydra app over ``conf/`` that trains every stage.

    globaldiff-train task=vae                                   # pretrain the motion VAE
    globaldiff-train task=generator vae_ckpt_path=.../last.ckpt  # train GlobalDiff
    globaldiff-train model=paper representation=local loss.latent=0 trainer.max_steps=20

:func:`train` is a plain function of a composed config, so tests (and notebooks) call it directly.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger(__name__)

__all__ = ["CONFIG_DIR", "build_module", "load_config", "main", "train"]


def _config_dir() -> Path:
    """``conf/`` of the checkout this package runs from (``GLOBALDIFF_CONFIG_DIR`` overrides)."""
    override = os.environ.get("GLOBALDIFF_CONFIG_DIR")
    if override:
        return Path(override).resolve()
    return Path(__file__).resolve().parents[3] / "conf"


CONFIG_DIR = _config_dir()


def load_config(
    overrides: list[str] | tuple[str, ...] = (),
    config_name: str = "train",
    run_dir: str | Path | None = None,
) -> DictConfig:
    """The config ``globaldiff-<config_name>`` would run with ``overrides``, for notebooks and tests
    that call :func:`train` (or ``evaluate``, ``generate``) directly.

    ``run_dir`` stands in for Hydra's output directory (default: the ``hydra.run.dir`` a command
    line run would use); the ``hydra`` node itself is dropped.
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name, overrides=list(overrides), return_hydra_config=True)
        HydraConfig.instance().set_config(cfg)
    with open_dict(cfg):
        cfg.run_dir = str(run_dir if run_dir is not None else cfg.hydra.run.dir)
        del cfg.hydra
    return cfg


def build_module(cfg: DictConfig, audio_dim: int):
    """The LightningModule of ``cfg.task`` with its networks and losses instantiated from the config."""
    from hydra.utils import instantiate

    kind = cfg.representation.kind
    if cfg.task.name == "generator":
        from ..lightning import check_vae_given

        check_vae_given(cfg.loss.latent, cfg.vae_ckpt_path)
        network = instantiate(cfg.model.generator, audio_dim=audio_dim)
        face = instantiate(cfg.model.face, audio_dim=audio_dim) if cfg.model.get("face") else None
        module = instantiate(
            cfg.task.module, network=network, face=face, losses=instantiate(cfg.loss),
            representation=kind, vae_ckpt_path=cfg.vae_ckpt_path, seed_frames=cfg.data.seed_frames,
        )  # fmt: skip
        # Set after instantiate, which would otherwise build the encoder from its _target_. Saved
        # in the checkpoint, so generation from a speech file computes the training features.
        module.hparams.audio_config = OmegaConf.to_container(cfg.audio, resolve=True)
        return module
    if cfg.task.name == "vae":
        return instantiate(cfg.task.module, vae=instantiate(cfg.model.vae), representation=kind)
    if cfg.task.name == "evaluator":
        return instantiate(
            cfg.task.module, autoencoder=instantiate(cfg.model.evaluator), representation=kind
        )
    raise ValueError(f"unknown task {cfg.task.name!r}: choose task=generator, vae or evaluator")


def _print_config(cfg: DictConfig) -> None:
    from rich.console import Console
    from rich.syntax import Syntax

    Console().print(Syntax(OmegaConf.to_yaml(cfg, resolve=False), "yaml", theme="ansi_dark"))


def train(cfg: DictConfig) -> dict[str, Any]:
    """Train the stage ``cfg.task`` and return its final metrics and checkpoint paths.

    Returns ``{"metrics": {name: float}, "run_dir": str, "last_ckpt": str | None,
    "best_ckpt": str | None}``.
    """
    import lightning as L
    from hydra.utils import instantiate

    run_dir = Path(cfg.run_dir)
    L.seed_everything(cfg.seed, workers=True)
    if cfg.get("print_config") and int(os.environ.get("LOCAL_RANK", 0)) == 0:
        _print_config(cfg)
    audio = instantiate(cfg.audio)
    data_overrides = dict(cfg.task.get("data_overrides") or {})
    data = instantiate(
        cfg.data, representation=cfg.representation.kind, audio=audio, **data_overrides
    )
    module = build_module(cfg, audio.dim)
    callbacks = [instantiate(c) for c in (cfg.get("callbacks") or {}).values() if c is not None]
    loggers = [instantiate(c) for c in (cfg.get("logger") or {}).values() if c is not None]
    trainer = instantiate(
        cfg.trainer, callbacks=callbacks, logger=loggers or False, default_root_dir=str(run_dir)
    )
    ckpt_path = cfg.get("ckpt_path")
    if ckpt_path == "last":
        ckpt_path = str(run_dir / "checkpoints" / "last.ckpt")
    trainer.fit(module, datamodule=data, ckpt_path=ckpt_path)
    checkpoints = [c for c in callbacks if isinstance(c, L.pytorch.callbacks.ModelCheckpoint)]
    best = next((c.best_model_path for c in checkpoints if c.monitor and c.best_model_path), None)
    last = next((c.last_model_path for c in checkpoints if c.last_model_path), None)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    if cfg.get("test"):  # the test split, once, with the checkpoint selected on validation
        trainer.test(module, datamodule=data, ckpt_path=best)
        metrics |= {
            k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("test/")
        }
    return {
        "metrics": metrics,
        "run_dir": str(run_dir),
        "last_ckpt": last,
        "best_ckpt": best,
    }


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def main(cfg: DictConfig) -> None:
    from hydra.errors import InstantiationException

    try:
        result = train(cfg)
    except InstantiationException as error:  # report the user's error, not Hydra's wrapper
        cause = error.__cause__ or error
        if not isinstance(cause, FileNotFoundError | ValueError):
            raise
        log.error("%s", cause)
        raise SystemExit(2) from error
    except (FileNotFoundError, ValueError) as error:
        log.error("%s", error)
        raise SystemExit(2) from error
    log.info("run directory: %s", result["run_dir"])
    if result["last_ckpt"]:
        log.info("last checkpoint: %s", result["last_ckpt"])


if __name__ == "__main__":
    main()
