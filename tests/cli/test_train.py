"""The Hydra config tree composes in every combination, and ``train(cfg)`` runs each stage."""

from __future__ import annotations

from pathlib import Path

import pytest

from globaldiff.cli.train import CONFIG_DIR, train

from ..configs import FAST, compose_config

GROUPS = {
    "data": ["synthetic", "beat2_all", "beat2_speaker2"],
    "paths": ["default"],
    "audio": ["librosa", "wavlm"],
    "loss": ["default"],
    "metrics": ["default"],
    "pretrain": ["default"],
    "representation": ["global", "local"],
    "model": ["small", "paper", "official", "official_small"],
    "model/face": ["small", "paper", "official"],
    "task": ["quickstart", "generator", "vae", "evaluator"],
    "trainer": ["cpu", "gpu", "ddp", "ddp_sim", "multinode"],
    "logger": ["csv", "tensorboard", "wandb", "many", "none"],
    "callbacks": ["default", "evaluation", "media"],
    "experiment": ["quickstart", "paper_all_speakers", "paper_speaker2", "ablation_synthetic"],
    "debug": ["fast_dev_run", "overfit", "nonfinite"],
    "hparams_search": ["optuna", "ablation_grid"],
    "hydra/launcher": ["basic", "slurm", "submitit_slurm"],
    "hydra/output": ["globaldiff", "default"],
    "+ablation": ["local", "global", "global_lj", "global_lj_ls", "global_lj_ls_lm"],
}


@pytest.mark.parametrize(
    ("group", "option"), [(g, o) for g, options in GROUPS.items() for o in options]
)
def test_every_option_composes(tmp_path, group, option):
    cfg = compose_config(tmp_path, [f"{group}={option}"])
    assert cfg.task.name in ("quickstart", "generator", "vae", "evaluator")
    assert cfg.data._target_.endswith("Beat2DataModule")
    assert cfg.model.generator.width in (128, 384)


def test_configs_on_disk_are_the_ones_listed():
    on_disk = {str(p.parent.relative_to(CONFIG_DIR)): p.stem for p in CONFIG_DIR.glob("**/*.yaml")}
    listed = {g.lstrip("+") for g in GROUPS}
    assert set(on_disk) - {"."} <= listed
    for group in listed:
        names = {p.stem for p in (CONFIG_DIR / group).glob("*.yaml")}
        assert names <= set(GROUPS.get(group, GROUPS.get(f"+{group}", []))), group


def test_every_app_shares_one_output_config_and_self_position():
    """train, eval and generate take their run and sweep folders from conf/hydra/output, each
    under its own run_group, and put _self_ first in their defaults list."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    groups = {"train": "runs/quickstart", "eval": "eval/val", "generate": "generate"}
    runs = set()
    for app, group in groups.items():
        text = (CONFIG_DIR / f"{app}.yaml").read_text()
        assert text.split("defaults:\n", 1)[1].startswith("  - _self_\n"), app
        assert "\nhydra:" not in text, app  # no block of its own
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = compose(app, return_hydra_config=True)
        runs.add(OmegaConf.to_container(cfg.hydra.run, resolve=False)["dir"])
        assert cfg.run_group == group
    GlobalHydra.instance().clear()
    assert runs == {"${paths.output_dir}/${run_group}/${run_stamp:%Y-%m-%d_%H-%M-%S}"}


def test_the_ablation_rows_are_the_papers():
    rows = []
    for name in GROUPS["+ablation"]:
        cfg = compose_config(Path("/tmp/unused"), [f"+ablation={name}"])
        rows.append(
            (cfg.ablation.label, cfg.representation.kind, cfg.loss.anchor, cfg.loss.angular,
             cfg.loss.latent, cfg.loss.position)
        )  # fmt: skip
    assert rows == [
        ("local", "local", 0, 0, 0, 1.0),
        ("global", "global", 0, 0, 0, 1.0),
        ("global + L_j", "global", 1, 0, 0, 1.0),
        ("global + L_j + L_s", "global", 1, 1, 0, 1.0),
        ("global + L_j + L_s + L_m", "global", 1, 1, 0.2, 1.0),
    ]


def test_experiments_and_debug_configs_set_what_they_say(tmp_path):
    paper = compose_config(tmp_path, ["experiment=paper_all_speakers"])
    assert (paper.model.generator.width, paper.trainer.devices, paper.trainer.strategy) == (
        384,
        4,
        "ddp",
    )
    # the official schedule: batch 128 per GPU, Adam 1e-4 constant, value clipping, fp32, no EMA
    assert paper.data.speakers == "all" and paper.data.batch_size == 128
    module = paper.task.module
    assert (module.optimizer._target_, module.optimizer.lr, module.optimizer.weight_decay) == (
        "torch.optim.Adam", 1e-4, 0.0,
    )  # fmt: skip
    assert module.scheduler is None and module.ema_decay == 0.0
    assert (paper.trainer.precision, paper.trainer.max_epochs) == (32, 1000)
    assert (paper.trainer.gradient_clip_val, paper.trainer.gradient_clip_algorithm) == (
        1.0, "value",
    )  # fmt: skip
    assert paper.audio._target_.endswith("PretrainedSpeechFeatures")
    speaker2 = compose_config(tmp_path, ["experiment=paper_speaker2"])
    assert list(speaker2.data.speakers) == [2] and speaker2.data.batch_size == 128
    assert paper.pretrain.vae.max_epochs == 200  # experiments override the primary config
    debug = compose_config(Path("/tmp/unused"), ["debug=fast_dev_run"])
    assert debug.trainer.fast_dev_run is True and debug.print_config is False and not debug.logger
    optuna = compose_config(tmp_path, ["hparams_search=optuna"])
    assert optuna.optimized_metric == "val/fgd"
    assert compose_config(tmp_path, ["debug=overfit"]).trainer.overfit_batches == 4
    synthetic = compose_config(tmp_path, ["experiment=ablation_synthetic", "+ablation=local"])
    assert (synthetic.trainer.max_steps, synthetic.trainer.max_epochs) == (4000, -1)
    assert synthetic.task.name == "quickstart" and synthetic.task.render_clip is False
    assert synthetic.representation.kind == "local"  # the ablation row still applies
    main_job = compose_config(tmp_path, [])
    assert main_job.task.name == "quickstart" and main_job.task.evaluate_splits == ["val", "test"]
    assert main_job.vae_ckpt_path == "auto" and main_job.evaluator_ckpt_path == "auto"
    # The CPU budget setting: the quickstart trains on channel-normalised frames; the paper
    # experiments and the synthetic ablation keep the official raw frames.
    assert main_job.task.module.motion_normalization == "channel"
    assert compose_config(tmp_path, ["task=generator"]).task.module.motion_normalization == "none"
    for experiment in (paper, speaker2, synthetic):
        assert experiment.task.module.motion_normalization == "none"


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
    cfg = compose_config(tmp_path, ["task=generator", "vae_ckpt_path=null", *FAST])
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
