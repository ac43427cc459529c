"""The experiment framework end to end: every stage under fast_dev_run, the quickstart pipeline,
shared pretrained artefacts, resume, trackers, DDP and multiruns (subprocesses, like a user)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from globaldiff.cli.train import train

from ..configs import FAST, compose_config

PROJECT = Path(__file__).resolve().parents[2]


def run_train(args: list[str], cwd: Path, timeout: int = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "GLOBALDIFF_ROOT": str(cwd), "WANDB_MODE": "offline"}
    env.pop("LOCAL_RANK", None)
    env.pop("WANDB_SERVICE", None)  # not the wandb service of an in-process test
    done = subprocess.run(
        [sys.executable, "-m", "globaldiff.cli.train", *args],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done


@pytest.mark.parametrize("task", ["vae", "evaluator", "generator", "quickstart"])
def test_fast_dev_run_of_every_stage(tmp_path, task):
    cfg = compose_config(tmp_path, [f"task={task}", "debug=fast_dev_run", *FAST[-2:]])
    result = train(cfg)
    assert result["metrics"]["train/loss"] > 0
    if task == "quickstart":  # evaluated in memory (fast_dev_run writes no checkpoint)
        record = json.loads((Path(result["run_dir"]) / "results.json").read_text())
        assert set(record["splits"]) == {"val", "test"}
        assert record["splits"]["test"]["num_sequences"] >= 1
        assert (Path(result["run_dir"]) / "media" / "clip.mp4").is_file()


def test_pretrained_vae_and_evaluator_are_built_once_and_shared(tmp_path):
    from functools import partial

    from globaldiff.pretrained import pretrained_checkpoint

    built = pretrained_checkpoint
    pretrained = partial(built, train_fn=train)  # building runs the train function it is given
    cfg = compose_config(tmp_path / "a", ["task=quickstart", *FAST])
    first = pretrained(cfg, "vae"), pretrained(cfg, "evaluator")
    stamps = [p.stat().st_mtime_ns for p in first]
    other = compose_config(tmp_path / "b", ["task=quickstart", "+ablation=local", "seed=3", *FAST])
    other.pretrain.dir = cfg.pretrain.dir
    assert built(other, "evaluator") == first[1]  # any representation and seed; no train_fn needed
    assert [p.stat().st_mtime_ns for p in first] == stamps  # found, not retrained
    with pytest.raises(ValueError, match="pass train_fn"):
        built(other, "vae")  # the VAE encodes the representation: not cached yet
    assert pretrained(other, "vae") != first[0]
    assert json.loads((first[0].parents[1] / "key.json").read_text())["task"] == "vae"


def test_resume_from_last_continues_the_step_count(tmp_path):
    overrides = ["task=generator", "loss.latent=0", *FAST]
    first = train(compose_config(tmp_path, overrides))
    assert torch.load(first["last_ckpt"], weights_only=False)["global_step"] == 4
    resumed = train(compose_config(tmp_path, [*overrides, "ckpt_path=last", "trainer.max_steps=8"]))
    state = torch.load(resumed["last_ckpt"], weights_only=False)
    assert state["global_step"] == 8
    assert state["optimizer_states"][0]["state"]  # Adam moments came along
    assert "ema.blocks.0.attention.in_proj_weight" in state["state_dict"] or any(
        k.startswith("ema.") for k in state["state_dict"]
    )
    # A missing explicit checkpoint is an error, not a fresh start.
    with pytest.raises((FileNotFoundError, ValueError, RuntimeError)):
        train(compose_config(tmp_path / "x", [*overrides, f"ckpt_path={tmp_path}/none.ckpt"]))


def test_ckpt_path_last_without_a_checkpoint_starts_fresh(tmp_path):
    result = train(
        compose_config(tmp_path, ["task=generator", "loss.latent=0", "ckpt_path=last", *FAST])
    )
    assert torch.load(result["last_ckpt"], weights_only=False)["global_step"] == 4


def test_wandb_offline_one_run_per_job_and_tensorboard(tmp_path, monkeypatch):
    import wandb

    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.netrc key: offline
    runs = []
    for seed in (0, 1):
        cfg = compose_config(
            tmp_path / f"job{seed}",
            ["task=generator", "loss.latent=0", "logger=many", f"seed={seed}", *FAST],
        )
        result = train(cfg)
        assert wandb.run is None  # finished before the next job
        run_dir = Path(result["run_dir"])
        runs += list((run_dir / "wandb").glob("offline-run-*"))
        assert list((run_dir / "tensorboard").glob("events.out.tfevents.*"))
        assert (run_dir / "metrics.csv").is_file() and (run_dir / "config_resolved.yaml").is_file()
    assert len(runs) == 2 and len({r.name for r in runs}) == 2
    assert not (tmp_path / ".cache" / "wandb").exists()


@pytest.mark.slow  # a sweep of DDP jobs, ~50 s (one DDP run: test_single_ddp_sim_run_...)
def test_ddp_sim_multirun_trains_each_job_on_two_processes_over_all_data(tmp_path):
    sweep = tmp_path / "sweep"
    run_train(
        ["-m", "trainer=ddp_sim", "task=generator", "loss.latent=0", "seed=0,1",
         "+callbacks.coverage._target_=globaldiff.lightning.coverage.TrainingCoverage",
         f"hydra.sweep.dir={sweep}", "print_config=false", *FAST],
        tmp_path,
    )  # fmt: skip
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert [j.name for j in jobs] == ["0", "1"]  # one directory per job, none per rank
    for job in jobs:
        ranks = [json.loads(p.read_text()) for p in sorted((job / "coverage").glob("rank*.json"))]
        assert [r["rank"] for r in ranks] == [0, 1]
        assert all(r["world_size"] == 2 for r in ranks)
        assert ranks[0]["pid"] != ranks[1]["pid"]
        seen = set(ranks[0]["indices"]) | set(ranks[1]["indices"])
        assert seen == set(range(ranks[0]["dataset_size"]))
        assert (job / "checkpoints" / "last.ckpt").is_file()
        # rank 1 logs beside rank 0 (train_ddp_process_1.log), it makes no folder of its own
        assert not [p for p in job.iterdir() if p.is_dir() and p.name.startswith("train_ddp")]
        assert (job / "train_ddp_process_1.log").is_file()


def test_single_ddp_sim_run_leaves_one_run_directory_and_its_final_state(tmp_path):
    """One ddp_sim run: one run directory, both ranks trained, and last.ckpt at the last step
    though it is off the validation grid (7 steps, validation every 5)."""
    run_dir = tmp_path / "outputs" / "one"
    run_train(
        ["trainer=ddp_sim", "task=generator", "loss.latent=0", f"hydra.run.dir={run_dir}",
         "+callbacks.coverage._target_=globaldiff.lightning.coverage.TrainingCoverage", *FAST,
         "trainer.max_steps=7", "trainer.max_epochs=-1", "trainer.val_check_interval=5"],
        tmp_path,
    )  # fmt: skip
    assert [p.name for p in (tmp_path / "outputs").iterdir()] == ["one"]
    assert len(list((run_dir / "coverage").glob("rank*.json"))) == 2
    state = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=False)
    assert state["global_step"] == 7


@pytest.mark.slow  # Optuna trials, ~65 s (a sweep: the tiny multirun of tests/test_report.py)
def test_optuna_sweep_runs_trials_on_the_returned_metric(tmp_path):
    sweep = tmp_path / "optuna"
    done = run_train(
        ["-m", "hparams_search=optuna", "hydra.sweeper.n_trials=2",
         "hydra.sweeper.sampler.n_startup_trials=2", "task=generator", "loss.latent=0",
         "callbacks=evaluation", "callbacks.evaluation.every_n_epochs=1",
         f"hydra.sweep.dir={sweep}", "print_config=false", *FAST],
        tmp_path,
    )  # fmt: skip
    assert "Best value:" in done.stdout + done.stderr
    best = (sweep / "optimization_results.yaml").read_text()
    assert "best_params" in best and "best_value" in best


# max_steps off the validation grid: the steps after the last validation must reach last.ckpt.
OFF_GRID = ["trainer.max_steps=13", "trainer.max_epochs=-1", "trainer.val_check_interval=10"]


def test_last_checkpoint_is_the_final_state(tmp_path):
    cfg = compose_config(tmp_path, ["task=vae", *FAST, *OFF_GRID])
    result = train(cfg)
    assert torch.load(result["last_ckpt"], weights_only=False)["global_step"] == 13
    # and every N steps in between, before any validation
    cfg = compose_config(
        tmp_path / "periodic",
        ["task=vae", *FAST, "trainer.max_steps=3", "trainer.val_check_interval=3",
         "callbacks.last_checkpoint.every_n_steps=2"],
    )  # fmt: skip
    from globaldiff.lightning.checkpointing import LastCheckpoint

    saved = []
    original = LastCheckpoint._save

    def recording(self, trainer):
        saved.append(trainer.global_step)
        original(self, trainer)

    LastCheckpoint._save = recording
    try:
        periodic = train(cfg)
    finally:
        LastCheckpoint._save = original
    # step 2 (periodic); at step 3 the validation's ModelCheckpoint already wrote the final state
    assert saved == [2]
    assert torch.load(periodic["last_ckpt"], weights_only=False)["global_step"] == 3


def test_periodic_last_checkpoint_at_a_validation_step_keeps_best_selection(tmp_path):
    # every_n_steps on the validation grid: each validation step is also a periodic save
    cfg = compose_config(
        tmp_path,
        ["task=vae", *FAST, "trainer.max_steps=12", "trainer.max_epochs=-1",
         "callbacks.last_checkpoint.every_n_steps=4"],
    )  # fmt: skip
    result = train(cfg)
    from globaldiff.tracking import read_metrics_rows

    _, rows = read_metrics_rows(Path(result["run_dir"]) / "metrics.csv")
    val = {int(r["step"]) + 1: float(r["val/loss"]) for r in rows if r.get("val/loss")}
    assert sorted(val) == [4, 8, 12]
    assert result["best_ckpt"], "no best checkpoint: the validations' top-k saves were skipped"
    best = torch.load(result["best_ckpt"], weights_only=False)["global_step"]
    assert best == min(val, key=val.get)


def test_the_evaluated_checkpoint_is_a_switch():
    """task.evaluate_checkpoint: best (default) or last; the synthetic ablation scores the model
    after all its steps (its best-on-val/loss checkpoint is an early one)."""
    from omegaconf import OmegaConf

    from globaldiff.config import load_config
    from globaldiff.training import _scored_checkpoint

    assert load_config([]).task.evaluate_checkpoint == "best"
    assert load_config(["experiment=ablation_synthetic"]).task.evaluate_checkpoint == "last"
    cfg = OmegaConf.create({"task": {"evaluate_checkpoint": "last"}})
    assert _scored_checkpoint(cfg, "best.ckpt", "last.ckpt") == "last.ckpt"
    assert _scored_checkpoint(cfg, "best.ckpt", None) == "best.ckpt"
    cfg.task.evaluate_checkpoint = "best"
    assert _scored_checkpoint(cfg, "best.ckpt", "last.ckpt") == "best.ckpt"
    assert _scored_checkpoint(cfg, None, "last.ckpt") == "last.ckpt"
    cfg.task.evaluate_checkpoint = "middle"
    with pytest.raises(ValueError, match="best or last"):
        _scored_checkpoint(cfg, "best.ckpt", "last.ckpt")
