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


def test_a_pretraining_job_is_one_device_whatever_the_job_that_asks(tmp_path):
    """pretrain.job (conf/pretrain/default.yaml) over a DDP, debug config: one process, no
    debug mode, no test, nothing resumed, no nested pretrained artefacts; pretrain.<stage> last."""
    from globaldiff.pretrained import _pretraining_config

    cfg = compose_config(tmp_path, ["trainer=ddp_sim", "debug=fast_dev_run", "ckpt_path=last"])
    sub = _pretraining_config(cfg, "evaluator", tmp_path / "stage", part="hands")
    assert (sub.trainer.devices, sub.trainer.strategy, sub.trainer.fast_dev_run) == (
        1,
        "auto",
        False,
    )
    assert sub.test is False and sub.ckpt_path is None and sub.evaluator_ckpt_path is None
    assert sub.trainer.max_steps == cfg.pretrain.evaluator.max_steps  # the stage's own length
    assert sub.task.name == "evaluator" and sub.task.module.part == "hands"
    assert cfg.trainer.devices != 1 and cfg.ckpt_path == "last"  # the asking job is unchanged
    with open_dict(cfg):
        del cfg.pretrain.job
    with pytest.raises(ValueError, match="no 'job' node"):
        _pretraining_config(cfg, "vae", tmp_path / "stage")
