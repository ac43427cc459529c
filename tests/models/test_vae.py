"""The multi-scale motion VAE and its LightningModule: shapes, training, freezing, checkpoints."""

from __future__ import annotations

import math
import time
from pathlib import Path
from types import SimpleNamespace

import lightning as L
import pytest
import torch
from torch import nn

from globaldiff.data.datamodule import Beat2DataModule
from globaldiff.kinematics import Skeleton
from globaldiff.lightning.vae_module import MotionVAEModule
from globaldiff.models.vae import MultiScaleMotionVAE
from globaldiff.representation import MotionRepresentation
from tests.data.conftest import write_recording, write_split


@pytest.fixture(autouse=True)
def single_thread():
    """Run each test on one intra-op thread, then restore the setting.

    On the 2-core CI machine a second busy process (pytest-xdist, a parallel job) makes OpenMP's
    2 threads contend: a training step measured 4.3 s instead of 38 ms single-threaded.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# Small enough for CPU tests; the default network is only built for shapes and its size.
SMALL = {"width": 64, "latent_dim": 32, "depth": 1, "heads": 4}


def structured_windows(n: int, frames: int = 60, seed: int = 0) -> dict[str, torch.Tensor]:
    """``n`` smooth motion windows (sinusoidal local axis-angle poses, drifting root), raw frames
    in the global representation, plus neutral rest joints: the fields of a MotionBatch that the
    VAE reads."""
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(frames) / 30.0
    freq = 0.2 + 0.8 * torch.rand(n, 1, 165, generator=g)
    phase = 6.0 * torch.rand(n, 1, 165, generator=g)
    poses = 0.3 * torch.sin(2 * math.pi * freq * t[:, None] + phase)
    trans = torch.stack((0.05 * torch.sin(t), torch.full_like(t, 1.29), 0.02 * t), dim=-1).expand(
        n, frames, 3
    )
    motion = MotionRepresentation("global").from_axis_angle(poses, trans).float()
    return {"motion": motion, "rest_joints": Skeleton.smplx().rest_joints.expand(n, 55, 3)}


def fitted_module(
    batch: dict[str, torch.Tensor], dropout: float = 0.0, **kwargs
) -> MotionVAEModule:
    module = MotionVAEModule(MultiScaleMotionVAE(**SMALL, dropout=dropout), **kwargs)
    flat = batch["motion"].reshape(-1, 333)
    module.normalizer.set_stats(flat.mean(0), flat.std(0))
    return module


# ---------------------------------------------------------------------- network


@pytest.mark.parametrize("frames", [60, 32])
def test_default_network_shapes_and_size(frames):
    torch.manual_seed(0)
    vae = MultiScaleMotionVAE()
    params = sum(p.numel() for p in vae.parameters())
    print(f"MultiScaleMotionVAE() parameters: {params / 1e6:.2f} M")
    assert 3e6 < params < 10e6
    x = torch.randn(2, frames, 333)
    out = vae(x)
    assert out["recon"].shape == (2, frames, 333)
    expected = [(2, frames // 2, 128), (2, frames // 4, 128)]
    for key in ("mu", "logvar", "z"):
        assert [tuple(t.shape) for t in out[key]] == expected
    assert vae.config == {
        "motion_dim": 333, "width": 256, "latent_dim": 128, "depth": 2, "heads": 4, "dropout": 0.0,
    }  # fmt: skip


def test_encode_decode_round_trip_and_means():
    torch.manual_seed(0)
    vae = MultiScaleMotionVAE(**SMALL).eval()
    x = torch.randn(3, 60, 333)
    posteriors = vae.encode(x)
    assert [tuple(mu.shape) for mu, _ in posteriors] == [(3, 30, 32), (3, 15, 32)]
    assert all(mu.shape == logvar.shape for mu, logvar in posteriors)
    assert vae.decode([mu for mu, _ in posteriors]).shape == (3, 60, 333)

    means = vae.latent_means(x)
    deterministic = vae(x, sample=False)
    for mean, (mu, _), mu_fwd, z in zip(
        means, posteriors, deterministic["mu"], deterministic["z"], strict=True
    ):
        assert torch.equal(mean, mu) and torch.equal(mean, mu_fwd) and torch.equal(z, mu)
    sampled = vae(x, sample=True)
    assert not torch.equal(sampled["z"][0], sampled["mu"][0])
    assert torch.allclose(vae(x, sample=False)["recon"], deterministic["recon"])


def test_bad_shapes_are_rejected():
    vae = MultiScaleMotionVAE(**SMALL)
    with pytest.raises(ValueError, match="multiple of 4"):
        vae.encode(torch.randn(1, 30, 333))
    with pytest.raises(ValueError, match=r"\(B, T, 333\)"):
        vae.encode(torch.randn(1, 60, 330))
    with pytest.raises(ValueError, match="twice as long"):
        vae.decode([torch.randn(1, 30, 32), torch.randn(1, 16, 32)])
    with pytest.raises(ValueError, match="divisible by heads"):
        MultiScaleMotionVAE(width=30, heads=4)


def test_masked_frames_are_replaced_by_the_mask_token():
    torch.manual_seed(0)
    vae = MultiScaleMotionVAE(**SMALL).eval()
    with torch.no_grad():
        vae.mask_token.normal_()
    mask = torch.ones(2, 60, dtype=torch.bool)
    a = vae.latent_means(vae.mask_token.expand(2, 60, 333))
    b = [mu for mu, _ in vae.encode(torch.randn(2, 60, 333), frame_mask=mask)]
    assert all(torch.allclose(u, v, atol=1e-6) for u, v in zip(a, b, strict=True))


# ---------------------------------------------------------------------- training


def test_training_reduces_reconstruction_loss():
    # 4 windows, 120 steps: about 30x here (12x after 80 steps), a few seconds on 2 cores.
    steps = 120
    torch.manual_seed(0)
    batch = structured_windows(4)
    module = fitted_module(batch, lr=2e-3, kl_warmup_steps=0)
    optimizer = module.configure_optimizers()

    def eval_recon() -> float:
        module.eval()
        with torch.no_grad():
            value = float(module.losses(batch, train=False)["loss_recon"])
        module.train()
        return value

    before = eval_recon()
    start = time.perf_counter()
    for _ in range(steps):
        loss = module.losses(batch, train=True)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    seconds = time.perf_counter() - start
    after = eval_recon()
    print(
        f"recon {before:.4f} -> {after:.4f} ({before / after:.1f}x) in {steps} steps, {seconds:.1f} s"
    )
    assert before / after > 5.0


def test_kl_weight_warms_up_linearly():
    module = MotionVAEModule(MultiScaleMotionVAE(**SMALL), kl_weight=1e-3, kl_warmup_steps=1000)
    assert module.current_kl_weight() == 0.0  # no trainer: step 0
    for step, expected in ((250, 2.5e-4), (1000, 1e-3), (5000, 1e-3)):
        module._trainer = SimpleNamespace(global_step=step)
        assert module.current_kl_weight() == pytest.approx(expected)


def test_losses_are_finite_in_the_local_representation():
    batch = structured_windows(2)
    batch["motion"] = MotionRepresentation("local").from_local_rotations(
        MotionRepresentation("global").local_rotations(batch["motion"]),
        batch["motion"][..., -3:],
    )
    module = fitted_module(batch, representation="local")
    terms = module.losses(batch)
    assert set(terms) == {"loss", "loss_recon", "loss_velocity", "loss_position", "loss_kl"}
    assert all(torch.isfinite(v) and v.ndim == 0 for v in terms.values())


# ---------------------------------------------------------------------- freezing


def test_frozen_latents_pass_gradients_to_the_input_only():
    torch.manual_seed(0)
    batch = structured_windows(2)
    # Dropout on: a frozen encoder must still be deterministic.
    module = fitted_module(batch, dropout=0.1)
    vae = module.frozen()
    assert vae is module and not module.training
    assert not any(p.requires_grad for p in module.parameters())

    # A parent's .train() (Lightning calls it at every fit) must not wake the frozen encoder.
    parent = nn.ModuleDict({"vae": module, "head": nn.Linear(2, 2)}).train()
    assert parent["head"].training and not module.training and not module.vae.training

    prediction = (batch["motion"] + 0.01 * torch.randn_like(batch["motion"])).requires_grad_()
    with torch.no_grad():
        target = module.latents(batch["motion"])
    assert not any(t.requires_grad for t in target)
    predicted = module.latents(prediction)
    assert all(
        torch.equal(a, b) for a, b in zip(predicted, module.latents(prediction), strict=True)
    )
    assert [tuple(t.shape) for t in predicted] == [(2, 30, 32), (2, 15, 32)]
    loss = sum(nn.functional.smooth_l1_loss(p, t) for p, t in zip(predicted, target, strict=True))
    loss.backward()
    assert prediction.grad is not None and torch.isfinite(prediction.grad).all()
    assert prediction.grad.abs().sum() > 0
    assert all(p.grad is None for p in module.parameters())

    module.unfreeze()
    assert module.training and all(p.requires_grad for p in module.parameters())


# ---------------------------------------------------------------------- setup and Lightning


def test_setup_needs_statistics_and_a_matching_representation():
    module = MotionVAEModule(MultiScaleMotionVAE(**SMALL))
    with pytest.raises(RuntimeError, match="needs motion statistics"):
        module.setup("fit")
    stats = {"motion_mean": torch.full((333,), 0.5), "motion_std": torch.full((333,), 2.0)}
    module._trainer = SimpleNamespace(
        datamodule=SimpleNamespace(representation=MotionRepresentation("local"), stats=stats)
    )
    with pytest.raises(ValueError, match="'local' representation"):
        module.setup("fit")
    module._trainer.datamodule.representation = MotionRepresentation("global")
    module.setup("fit")
    assert bool(module.normalizer.fitted) and torch.equal(
        module.normalizer.std, stats["motion_std"]
    )


def test_vae_config_is_checked_and_rebuilds_the_network():
    module = MotionVAEModule(vae_config=SMALL)
    assert module.hparams.vae_config == MultiScaleMotionVAE(**SMALL).config
    assert "vae" not in module.hparams
    with pytest.raises(ValueError, match="does not describe"):
        MotionVAEModule(MultiScaleMotionVAE(**SMALL), vae_config={**SMALL, "width": 128})


@pytest.fixture
def vae_corpus(tmp_path) -> Path:
    """4 short recordings (3 train, 1 val), 2 speakers, in BEAT2's layout."""
    root = tmp_path / "beat_english_v2.0.0"
    rows = [
        ("1_alice_0_1_1", "train", 150),
        ("1_alice_0_2_2", "train", 120),
        ("2_bruno_0_1_1", "train", 130),
        ("1_alice_0_3_3", "val", 90),
    ]
    for k, (recording_id, _, frames) in enumerate(rows):
        write_recording(root, recording_id, frames, seed=k)
    write_split(root, [(i, t) for i, t, _ in rows])
    return root


def test_lightning_fit_logs_and_checkpoint_reloads(vae_corpus, tmp_path):
    torch.manual_seed(0)
    data = Beat2DataModule(
        root=vae_corpus, cache_dir=tmp_path / "cache", batch_size=4, progress=False
    )
    module = MotionVAEModule(MultiScaleMotionVAE(**SMALL), kl_warmup_steps=10)
    trainer = L.Trainer(
        max_steps=3,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=True,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
    )
    trainer.fit(module, datamodule=data)

    metrics = trainer.callback_metrics
    for split in ("train", "val"):
        for name in ("loss", "loss_recon", "loss_velocity", "loss_position", "loss_kl"):
            assert f"{split}/{name}" in metrics, sorted(metrics)
            assert torch.isfinite(metrics[f"{split}/{name}"])

    stats = data.stats
    assert torch.equal(module.normalizer.mean, stats["motion_mean"])
    assert torch.equal(module.normalizer.std, stats["motion_std"].clamp_min(1e-4))

    path = trainer.checkpoint_callback.best_model_path
    assert path and Path(path).is_file()
    reloaded = MotionVAEModule.load_from_checkpoint(path).frozen()
    assert reloaded.vae.config == module.vae.config
    assert bool(reloaded.normalizer.fitted)
    assert torch.equal(reloaded.normalizer.mean, stats["motion_mean"])

    motion = next(iter(data.val_dataloader()))["motion"]
    module.frozen()
    with torch.no_grad():
        expected, actual = module.latents(motion), reloaded.latents(motion)
    assert [tuple(t.shape) for t in actual] == [(1, 30, 32), (1, 15, 32)]
    assert all(torch.equal(a, e) for a, e in zip(actual, expected, strict=True))


def test_input_is_raw_by_default_and_old_checkpoints_keep_their_normalisation(tmp_path):
    """The official VAEs read raw global 6D + translation; VAEs saved before the switch existed
    were trained on normalised frames and reload that way."""
    batch = structured_windows(2)
    raw = fitted_module(batch)
    assert raw.hparams.input_normalization == "none" and raw.hparams.mask_prob == 0.8
    with torch.no_grad():
        expected = raw.vae.latent_means(batch["motion"])
        got = raw.latents(batch["motion"])
    for a, b in zip(got, expected, strict=True):
        torch.testing.assert_close(a, b)
    channel = fitted_module(batch, input_normalization="channel")
    with torch.no_grad():
        normalised = channel.vae.latent_means(channel.normalizer.normalize(batch["motion"]))
        for a, b in zip(channel.latents(batch["motion"]), normalised, strict=True):
            torch.testing.assert_close(a, b)
    with pytest.raises(ValueError, match="input_normalization"):
        fitted_module(batch, input_normalization="global")
    checkpoint = {
        "state_dict": channel.state_dict(),
        "hyper_parameters": {
            k: v for k, v in channel.hparams.items() if k != "input_normalization"
        },
        "pytorch-lightning_version": L.__version__,
    }
    torch.save(checkpoint, tmp_path / "old.ckpt")
    old = MotionVAEModule.load_from_checkpoint(tmp_path / "old.ckpt")
    assert old.hparams.input_normalization == "channel"
