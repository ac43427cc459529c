"""Where the Hydra configs live, and composing one without a command line.

The configs ship inside the package (``globaldiff/conf``; in a checkout ``conf/`` links to it), so
an installed wheel runs every entry point. ``GLOBALDIFF_CONFIG_DIR`` points every entry point at
another tree (a copy with your own groups).
"""

from __future__ import annotations

import os
from pathlib import Path

from omegaconf import DictConfig

from .distributed import register_resolvers

__all__ = ["CONFIG_DIR", "compose_group", "config_dir", "load_config"]


def config_dir() -> Path:
    """The config tree: ``GLOBALDIFF_CONFIG_DIR`` when set, else the package's own ``conf/``."""
    override = os.environ.get("GLOBALDIFF_CONFIG_DIR")
    if override:
        return Path(override).resolve()
    return Path(__file__).resolve().parent / "conf"


CONFIG_DIR = config_dir()
register_resolvers()  # ${run_stamp:...} in hydra.run.dir, before Hydra composes a config


def load_config(
    overrides: list[str] | tuple[str, ...] = (),
    config_name: str = "train",
    run_dir: str | Path | None = None,
) -> DictConfig:
    """The config ``globaldiff-<config_name>`` would run with ``overrides``, for notebooks and tests
    that call :func:`globaldiff.training.train` (or ``evaluate``, ``generate``) directly.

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


def compose_group(group: str, option: str) -> DictConfig:
    """One option of a config group (``compose_group("task", "vae")``) composed by Hydra, so its
    defaults list and the search path apply, as when it is chosen on a command line.

    Inside a running Hydra app (``globaldiff-train -m``) it uses that app's search path and
    leaves its state (run directory, sweep, logging) untouched; elsewhere it initialises Hydra on
    :data:`CONFIG_DIR` for the call only.
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    name = f"{group}/{option}"
    if GlobalHydra.instance().is_initialized():
        return compose(name)[group]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(name)[group]
