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


def _fake_run(run_dir, cfg, finished: bool, checkpoint: bool = True):
    """A run directory as training leaves it: its start record, a last.ckpt, a finished.json."""
    import json

    from globaldiff.training import FINISHED_FILE, JOB_FILE, _fingerprint

    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / JOB_FILE).write_text(json.dumps({"config": _fingerprint(cfg)}))
    if checkpoint:
        (run_dir / "checkpoints").mkdir(exist_ok=True)
        (run_dir / "checkpoints" / "last.ckpt").write_bytes(b"")
    if finished:
        record = {"config": _fingerprint(cfg), "result": {"metrics": {}}}
        (run_dir / FINISHED_FILE).write_text(json.dumps(record))


@pytest.mark.parametrize("finished", [True, False])
def test_a_run_folder_of_another_model_is_never_resumed_as_this_job(tmp_path, finished):
    """ckpt_path=last in a folder whose training started with another row (here: the local
    representation, as a sweep rerun with other override lists numbers its jobs) is refused,
    naming what differs; a longer schedule or another batch size resumes it."""
    from globaldiff.training import _fingerprint, _finished_result

    run_dir = tmp_path / "job"
    base = ["ckpt_path=last", "loss.latent=0"]
    started = compose_config(tmp_path, [*base, "representation=local"])
    _fake_run(run_dir, started, finished)
    other = compose_config(tmp_path, base)
    with pytest.raises(ValueError, match=r"differs in representation\.kind.*same override lists"):
        _finished_result(other, run_dir, _fingerprint(other))
    longer = compose_config(
        tmp_path, [*base, "representation=local", "trainer.max_steps=99", "data.batch_size=3"]
    )
    assert _finished_result(longer, run_dir, _fingerprint(longer)) is None  # resumes
    assert not (run_dir / "finished.json").exists()  # no longer counts as finished


def test_without_a_checkpoint_nothing_is_resumed_so_nothing_is_refused(tmp_path):
    from globaldiff.training import _fingerprint, _finished_result

    run_dir = tmp_path / "job"
    _fake_run(run_dir, compose_config(tmp_path, ["ckpt_path=last", "seed=1"]), False, False)
    other = compose_config(tmp_path, ["ckpt_path=last", "seed=2"])
    assert _finished_result(other, run_dir, _fingerprint(other)) is None


def test_the_generator_trains_under_bf16_mixed_with_every_constraint(tmp_path):
    """trainer=gpu's precision, bf16-mixed, on the CPU: every constraint term (hand-written
    backward passes included) goes through autocast and the optimizer steps."""
    from globaldiff.training import train

    from .configs import FAST, compose_config

    cfg = compose_config(
        tmp_path,
        ["task=generator", "trainer.precision=bf16-mixed", *FAST, "trainer.max_steps=2",
         "trainer.val_check_interval=2", "data.batch_size=2"],
    )  # fmt: skip
    result = train(cfg)
    metrics = result["metrics"]
    assert all(v == v for v in metrics.values())
    for term in ("angular", "position", "anchor", "latent"):
        assert metrics[f"train/loss_{term}"] > 0
