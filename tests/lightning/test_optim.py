"""Optimizers and schedules from _partial_ configs; checkpoints with the old keywords still load."""

from __future__ import annotations

import functools

import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from globaldiff.lightning.evaluator_module import EvaluatorModule
from globaldiff.lightning.optim import (
    adamw,
    as_config,
    configured_optimizers,
    linear_warmup,
    upgrade_legacy,
    warmup_config,
)
from globaldiff.lightning.vae_module import MotionVAEModule
from globaldiff.models.evaluator import MotionAutoencoder
from globaldiff.models.vae import MultiScaleMotionVAE
from globaldiff.pretrained import _module_key

TINY_VAE = {"width": 16, "latent_dim": 8, "depth": 1, "heads": 2}


def test_a_partial_from_hydra_becomes_the_config_it_came_from():
    node = {"_target_": "torch.optim.SGD", "_partial_": True, "lr": 0.1, "momentum": 0.9}
    made = instantiate(OmegaConf.create(node))
    assert isinstance(made, functools.partial)
    config = as_config(made, "optimizer")
    assert config == {**node, "_target_": "torch.optim.sgd.SGD"}
    optimizer = configured_optimizers([torch.nn.Parameter(torch.zeros(2))], config, None)
    assert isinstance(optimizer, torch.optim.SGD) and optimizer.defaults["momentum"] == 0.9


def test_the_warmup_schedule_steps_every_optimizer_step():
    params = [torch.nn.Parameter(torch.zeros(1))]
    built = configured_optimizers(params, adamw(1.0), warmup_config(4))
    optimizer, scheduler = built["optimizer"], built["lr_scheduler"]["scheduler"]
    assert built["lr_scheduler"]["interval"] == "step"
    rates = []
    for _ in range(6):
        rates.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        scheduler.step()
    assert rates == pytest.approx([0.25, 0.5, 0.75, 1.0, 1.0, 1.0])
    constant = linear_warmup(torch.optim.SGD(params, lr=0.5), 0)
    assert constant.get_last_lr() == [0.5]


def test_old_keywords_become_the_same_configs():
    optimizer, scheduler = upgrade_legacy(
        {"lr": 1e-4, "weight_decay": 0.01, "optimizer": "adam", "warmup_steps": 0},
        None, None, adamw(2e-4), "M",
    )  # fmt: skip
    assert optimizer == {
        "_target_": "torch.optim.Adam", "_partial_": True, "lr": 1e-4, "weight_decay": 0.01,
    }  # fmt: skip
    assert scheduler == warmup_config(0)
    # an old checkpoint's optimizer name arrives in the optimizer argument itself
    named, _ = upgrade_legacy({"lr": 3e-3}, "adamw", None, adamw(2e-4), "M")
    assert named["_target_"] == "torch.optim.AdamW" and named["lr"] == 3e-3
    with pytest.raises(TypeError, match="not both"):
        upgrade_legacy({"lr": 1e-3}, adamw(1e-3), None, adamw(2e-4), "M")
    with pytest.raises(TypeError, match=r"M got unexpected keyword arguments \['momentum'\]"):
        upgrade_legacy({"momentum": 0.9}, None, None, adamw(2e-4), "M")
    with pytest.raises(ValueError, match="optimizer must be one of"):
        upgrade_legacy({"optimizer": "sgd"}, None, None, adamw(2e-4), "M")


def test_vae_and_evaluator_store_the_config_and_reload_old_hyperparameters(tmp_path):
    vae = MotionVAEModule(MultiScaleMotionVAE(**TINY_VAE), lr=5e-4)  # the old keyword
    assert dict(vae.hparams.optimizer) == adamw(5e-4)
    assert "lr" not in vae.hparams and "legacy" not in vae.hparams
    assert vae.configure_optimizers().defaults["lr"] == 5e-4
    again = MotionVAEModule(**vae.hparams)  # what load_from_checkpoint does
    assert again.hparams.optimizer == vae.hparams.optimizer
    evaluator = EvaluatorModule(
        MotionAutoencoder(input_dim=330, width=16),
        optimizer=functools.partial(torch.optim.Adam, lr=1e-3),
    )
    assert evaluator.hparams.optimizer["_target_"] == "torch.optim.adam.Adam"
    assert isinstance(evaluator.configure_optimizers(), torch.optim.Adam)
    old = {k: v for k, v in evaluator.hparams.items() if k != "optimizer"}
    reloaded = EvaluatorModule(**old, lr=2e-3, weight_decay=0.0)  # an old checkpoint's hparams
    assert dict(reloaded.hparams.optimizer) == adamw(2e-3)


def test_pretrained_keys_keep_the_form_of_the_flat_adamw_settings():
    flat = {"kl_weight": 1e-4, "lr": 2e-4, "weight_decay": 0.0}
    nested = {"kl_weight": 1e-4, "optimizer": adamw(2e-4)}
    assert _module_key(nested) == flat
    adam = {"kl_weight": 1e-4, "optimizer": {**adamw(2e-4), "_target_": "torch.optim.Adam"}}
    assert _module_key(adam) == adam  # another optimizer is another key
    warm = {**nested, "scheduler": warmup_config(10)}
    assert _module_key(warm) == warm


def test_a_generator_checkpoint_with_the_old_keywords_loads_and_trains_the_same(tmp_path):
    """The hyper-parameters of checkpoints from before the _partial_ configs (measured on the
    sweep checkpoints of 2026-12-15): lr, weight_decay, warmup_steps and the optimizer's name."""
    import lightning as L

    from globaldiff.lightning import GlobalDiffModule
    from globaldiff.losses import ConstraintLosses
    from globaldiff.models.generator import TwoStreamFlowNet

    network = TwoStreamFlowNet(audio_dim=5, width=16, depth=1, heads=2, expression_dim=0)
    module = GlobalDiffModule(network, losses=ConstraintLosses(latent=0))
    old = {k: v for k, v in module.hparams.items() if k not in ("optimizer", "scheduler")}
    old |= {"lr": 1e-4, "weight_decay": 0.0, "warmup_steps": 0, "optimizer": "adam"}
    path = tmp_path / "old.ckpt"
    torch.save(
        {
            "state_dict": module.state_dict(),
            "hyper_parameters": old,
            "pytorch-lightning_version": L.__version__,
        },
        path,
    )
    loaded = GlobalDiffModule.load_from_checkpoint(path, map_location="cpu")
    assert dict(loaded.hparams.optimizer) == {
        "_target_": "torch.optim.Adam", "_partial_": True, "lr": 1e-4, "weight_decay": 0.0,
    }  # fmt: skip
    assert "lr" not in loaded.hparams and "warmup_steps" not in loaded.hparams
    built = loaded.configure_optimizers()
    assert isinstance(built["optimizer"], torch.optim.Adam)
    assert built["lr_scheduler"]["scheduler"].get_last_lr() == [1e-4]  # warmup 0: constant
    for name, value in module.state_dict().items():
        assert torch.equal(loaded.state_dict()[name], value), name


@pytest.mark.parametrize(
    ("precision", "clip", "fused"),
    [("bf16-mixed", 1.0, False), ("16-mixed", 1.0, False), ("bf16-mixed", 0.0, True),
     ("bf16-mixed", None, True), ("32-true", 1.0, True)],
)  # fmt: skip
def test_a_fused_optimizer_is_unfused_only_where_lightning_would_refuse_to_clip_it(
    precision, clip, fused
):
    from types import SimpleNamespace

    config = {"_target_": "torch.optim.AdamW", "_partial_": True, "lr": 1e-3, "fused": True}
    trainer = SimpleNamespace(precision=precision, gradient_clip_val=clip)
    built = configured_optimizers([torch.nn.Parameter(torch.zeros(2))], config, None, trainer)
    assert built.defaults["fused"] is fused
    assert config["fused"] is True  # the stored config is not changed
    outside = configured_optimizers([torch.nn.Parameter(torch.zeros(2))], config, None)
    assert outside.defaults["fused"] is True
