"""Composed configs for the tests: what ``globaldiff-train`` would run, under a temporary folder."""

from __future__ import annotations

from pathlib import Path

from globaldiff.config import load_config

__all__ = ["FAST", "compose_config"]

# A few steps of every stage: enough to exercise the code, not to learn.
FAST = [
    "trainer.max_steps=4",
    "trainer.max_epochs=1",
    "trainer.val_check_interval=4",
    "trainer.check_val_every_n_epoch=1",
    "+trainer.limit_val_batches=1",
    "trainer.log_every_n_steps=1",
    "data.batch_size=8",
    "trainer.enable_progress_bar=false",
    "pretrain.vae.max_steps=4",
    "pretrain.evaluator.max_steps=4",
    # Val and test of 1 minute (one recording per speaker) instead of 4: tests check mechanics.
    "data.synthetic.eval_minutes=1.0",
]


def compose_config(tmp_path: Path, overrides: list[str], config_name: str = "train"):
    """The config ``globaldiff-<config_name>`` would run, with its run directory under ``tmp_path``."""
    cfg = load_config(overrides, config_name, run_dir=tmp_path / "run")
    cfg.paths.root_dir = str(tmp_path)
    cfg.paths.cache_dir = str(
        tmp_path.parent / "shared-cache"
    )  # one synthetic corpus for all tests
    if "print_config" in cfg:
        cfg.print_config = False
    return cfg
