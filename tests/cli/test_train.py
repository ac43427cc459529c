"""The Hydra config tree composes in every combination, and ``train(cfg)`` runs each stage."""

from __future__ import annotations

from pathlib import Path

import pytest

from globaldiff.cli.train import CONFIG_DIR, train

from ..configs import FAST, compose_config

GROUPS = {
    "data": ["synthetic", "beat2_all", "beat2_speaker2"],
    "audio": ["librosa", "wavlm"],
    "representation": ["global", "local"],
    "model": ["small", "paper"],
    "task": ["generator", "vae", "evaluator"],
    "trainer": ["cpu", "gpu", "ddp", "ddp_sim"],
    "logger": ["csv", "none"],
    "callbacks": ["default", "evaluation", "media"],
}


@pytest.mark.parametrize(
    ("group", "option"), [(g, o) for g, options in GROUPS.items() for o in options]
)
def test_every_option_composes(tmp_path, group, option):
    cfg = compose_config(tmp_path, [f"{group}={option}"])
    assert cfg.task.name in ("generator", "vae", "evaluator")
    assert cfg.data._target_.endswith("Beat2DataModule")
    assert cfg.model.generator.width in (128, 384)


def test_configs_on_disk_are_the_ones_listed():
    on_disk = {p.parent.name for p in CONFIG_DIR.glob("*/*.yaml")}
    assert set(GROUPS) <= on_disk


@pytest.mark.parametrize("representation", ["global", "local"])
def test_generator_trains_and_writes_checkpoints_and_logs(tmp_path, representation):
    cfg = compose_config(
        tmp_path, ["task=generator", f"representation={representation}", "loss.latent=0", *FAST]
    )
    result = train(cfg)
    run = Path(result["run_dir"])
    assert (
        Path(result["last_ckpt"]) == run / "checkpoints" / "last.ckpt"
        and (run / "checkpoints" / "last.ckpt").is_file()
    )
    metrics = result["metrics"]
    for term in ("simple", "position", "anchor", "angular", "seed", "face"):
        assert f"train/loss_{term}" in metrics and f"val/loss_{term}" in metrics
    assert "train/loss" in metrics and "train/loss_latent" not in metrics
    assert (run / "metrics.csv").is_file()


def test_latent_constraint_without_a_vae_is_a_clear_error(tmp_path):
    cfg = compose_config(tmp_path, ["task=generator", *FAST])
    with pytest.raises(ValueError, match=r"globaldiff-train task=vae.*vae_ckpt_path"):
        train(cfg)


def test_vae_then_generator_with_the_latent_constraint(tmp_path):
    vae = train(compose_config(tmp_path / "vae", ["task=vae", *FAST]))
    assert {"train/loss", "train/loss_kl", "val/loss"} <= set(vae["metrics"])
    cfg = compose_config(
        tmp_path / "gen", ["task=generator", f"vae_ckpt_path={vae['last_ckpt']}", *FAST]
    )
    result = train(cfg)
    assert result["metrics"]["train/loss_latent"] > 0
