"""Sequence-level evaluation end to end: evaluator training, globaldiff-eval in one and two
processes (identical numbers), the training callback, and checkpoint selection on val/fgd."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from globaldiff.cli.train import train

from .configs import FAST, compose_config

EVAL_KEYS = {
    "fgd",
    "beat_align",
    "diversity",
    "face_mse",
    "face_lvd",
    "gt_beat_align",
    "gt_diversity",
    "num_sequences",
    "num_frames",
}


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    evaluator = train(compose_config(root / "evaluator", ["task=evaluator", *FAST]))
    generator = train(
        compose_config(root / "generator", ["task=generator", "loss.latent=0", *FAST])
    )
    return {"root": root, "evaluator": evaluator["last_ckpt"], "generator": generator["last_ckpt"]}


def _eval_config(tmp_path, checkpoints, extra=()):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from globaldiff.cli.train import CONFIG_DIR

    GlobalHydra.instance().clear()
    overrides = [
        f"ckpt_path={checkpoints['generator']}",
        f"evaluator_ckpt_path={checkpoints['evaluator']}",
        "steps=2",
        "trainer.enable_progress_bar=false",
        *extra,
    ]
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("eval", overrides=overrides, return_hydra_config=True)
        HydraConfig.instance().set_config(cfg)
    with open_dict(cfg):
        cfg.run_dir = str(tmp_path / "run")
        cfg.paths.root_dir = str(tmp_path)
        cfg.paths.cache_dir = str(checkpoints["root"].parent / "shared-cache")
        del cfg.hydra
    return cfg


def test_evaluate_writes_every_metric(tmp_path, checkpoints, capsys):
    from globaldiff.cli.eval import evaluate

    results = evaluate(_eval_config(tmp_path, checkpoints))
    written = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert set(written) >= EVAL_KEYS
    assert written["num_sequences"] == 4 and written["num_frames"] > 1000
    assert results["fgd"] == written["fgd"] and written["fgd"] >= 0
    assert 0 <= written["beat_align"] <= 1 and 0 <= written["gt_beat_align"] <= 1
    assert written["mean_pose_diversity"] == pytest.approx(
        0, abs=1e-5
    )  # a still pose has no diversity
    assert (
        written["gt_fgd"] < written["mean_pose_fgd"]
    )  # ground truth is closer to itself than a still pose
    assert "mean pose" in capsys.readouterr().out


def test_two_processes_give_the_same_numbers_as_one(tmp_path, checkpoints):
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("LOCAL_RANK", "NODE_RANK", "WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT")
    }
    env["GLOBALDIFF_ROOT"] = str(tmp_path)
    common = [
        f"ckpt_path={checkpoints['generator']}",
        f"evaluator_ckpt_path={checkpoints['evaluator']}",
        "steps=2",
        "max_sequences=3",
        f"paths.cache_dir={checkpoints['root'].parent / 'shared-cache'}",
        "trainer.enable_progress_bar=false",
    ]
    runs = {}
    for name, trainer in (("one", "cpu"), ("two", "ddp_sim")):
        out = tmp_path / name
        result = subprocess.run(
            [sys.executable, "-m", "globaldiff.cli.eval", *common, f"trainer={trainer}", f"hydra.run.dir={out}"],
            capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path,
        )  # fmt: skip
        assert result.returncode == 0, result.stderr[-3000:]
        runs[name] = json.loads((out / "metrics.json").read_text())
    assert runs["one"]["num_sequences"] == runs["two"]["num_sequences"] == 3  # 2 + 1: uneven shards
    for key, value in runs["one"].items():
        assert runs["two"][key] == pytest.approx(value, rel=1e-6, abs=1e-9), key


def test_callback_logs_metrics_and_selects_on_val_fgd(tmp_path, checkpoints):
    cfg = compose_config(
        tmp_path,
        [
            "task=generator",
            "loss.latent=0",
            "callbacks=evaluation",
            f"evaluator_ckpt_path={checkpoints['evaluator']}",
            "callbacks.evaluation.every_n_epochs=1",
            "callbacks.evaluation.max_sequences=2",
            "callbacks.evaluation.steps=1",
            *FAST,
        ],
    )
    result = train(cfg)
    assert {
        "val/fgd",
        "val/beat_align",
        "val/diversity",
        "val/gt_beat_align",
        "val/face_mse",
    } <= set(result["metrics"])
    assert (
        Path(result["best_ckpt"]).name.startswith("best-fgd")
        and Path(result["last_ckpt"]).name == "last.ckpt"
    )


def test_test_split_once_at_the_end(tmp_path, checkpoints):
    cfg = compose_config(
        tmp_path,
        [
            "task=generator",
            "loss.latent=0",
            "callbacks=evaluation",
            f"evaluator_ckpt_path={checkpoints['evaluator']}",
            "callbacks.evaluation.every_n_epochs=100",
            "callbacks.evaluation.max_sequences=1",
            "callbacks.evaluation.steps=1",
            "test=true",
            *FAST,
        ],
    )
    metrics = train(cfg)["metrics"]
    assert "val/fgd" not in metrics  # every_n_epochs not reached: no crash, no FGD checkpoint yet
    assert {"test/fgd", "test/beat_align", "test/loss"} <= set(metrics)


def test_missing_evaluator_is_a_clear_error(tmp_path):
    from globaldiff.lightning.evaluation import EvaluationCallback

    with pytest.raises(FileNotFoundError, match="task=evaluator"):
        EvaluationCallback(evaluator_ckpt_path=str(tmp_path / "none.ckpt"))
