"""globaldiff.training.build_module: the task's module class builds itself from the config."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf, open_dict

from globaldiff.lightning.evaluator_module import EvaluatorModule
from globaldiff.lightning.vae_module import MotionVAEModule
from globaldiff.training import build_module

from .configs import compose_config


@pytest.mark.parametrize(
    ("task", "expected"), [("vae", MotionVAEModule), ("evaluator", EvaluatorModule)]
)
def test_each_stage_builds_from_its_task_config(tmp_path, task, expected):
    cfg = compose_config(tmp_path, [f"task={task}"])
    module = build_module(cfg, audio_dim=7)
    assert type(module) is expected
    assert module.hparams.optimizer["lr"] == cfg.task.module.optimizer.lr


def test_a_hand_part_evaluator_reads_the_finger_joints_only(tmp_path):
    cfg = compose_config(tmp_path, ["task=evaluator", "+task.module.part=hands"])
    assert build_module(cfg, audio_dim=7).autoencoder.config["input_dim"] == 30 * 6


def test_a_module_class_without_from_config_is_refused_with_the_fix(tmp_path):
    cfg = compose_config(tmp_path, ["task=vae"])
    with open_dict(cfg):
        cfg.task.module = OmegaConf.create({"_target_": "torch.nn.Linear"})
    with pytest.raises(TypeError, match=r"torch.nn.Linear .* has no from_config"):
        build_module(cfg, audio_dim=7)
