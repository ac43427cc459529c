"""The authors' released files wired into training: ``vae_ckpt_path=official`` (the two masked
VAEs behind L_m) and ``model/face=official`` (the frozen face model feeding both streams), read
from a stand-in clone of the official repository whose files hold seeded weights in the release's
layout (the parity of each port with its reference: test_official.py)."""

from __future__ import annotations

import io
import zipfile

import pytest
import torch
import torch.nn.functional as F

from globaldiff.models.official import (
    RELEASED_FILES,
    OfficialFaceModel,
    load_official_latent_encoders,
    official_frames,
    released_file,
)

from ..official_files import LIBROSA_DIM, SMALL_FACE, write_official_clone


def test_released_files_are_found_in_a_clone_or_named_one_by_one(tmp_path):
    clone = write_official_clone(tmp_path / "GlobalDiff")
    assert released_file("face", repo=clone) == clone / RELEASED_FILES["face"]
    other = tmp_path / "elsewhere.pt"
    other.write_bytes(b"")
    assert released_file("masked_vae2", other, repo=clone) == other
    with pytest.raises(ValueError, match=r"neither official.repo=.* nor official.masked_vae3="):
        released_file("masked_vae3")
    with pytest.raises(FileNotFoundError, match=r"official face file not found: .*best.zip"):
        released_file("face", repo=tmp_path / "empty")


def test_official_latents_are_the_two_encoders_means_and_stay_frozen(tmp_path):
    """L_m's encoders: MaskedVAE2's and MaskedVAE3's means of raw frames, at 1/2 and 1/4 of the
    frame rate; eval mode (the released batch-norm statistics) even when asked to train."""
    clone = write_official_clone(tmp_path / "GlobalDiff")
    encoders = load_official_latent_encoders(repo=clone)
    frames = torch.randn(2, 60, 333)
    encoders.train()
    latents = encoders.latents(frames)
    assert [tuple(z.shape) for z in latents] == [(2, 30, 128), (2, 15, 128)]
    assert not encoders.training and not any(p.requires_grad for p in encoders.parameters())
    # given the official (rows') 6D form the VAEs were trained on
    torch.testing.assert_close(latents[0], encoders.masked_vae2(official_frames(frames))[0])
    # what TrainFixedExpressions.py adds: 0.2 x smooth-L1 (beta 0.02) per VAE, summed
    from globaldiff.losses import LatentLoss

    target = torch.randn(2, 60, 333)
    expected = sum(
        F.smooth_l1_loss(p, t, beta=0.02)
        for p, t in zip(encoders.latents(frames), encoders.latents(target), strict=True)
    )
    torch.testing.assert_close(LatentLoss(encoders.latents)(frames, target), expected)


def test_the_quickstart_trains_the_authors_whole_model_from_their_files(tmp_path):
    """``globaldiff-train model=official_small model/face=official vae_ckpt_path=official
    official.repo=<clone>``, the quickstart pipeline (training, evaluation, results): their
    network at the quickstart's width, L_m from the two released VAEs (no VAE of the project's is
    built), the frozen face model's raw expressions into both streams (not trained: no face
    term); the checkpoint rebuilds both networks for generation."""
    import json

    from globaldiff.lightning.globaldiff_module import GlobalDiffModule
    from globaldiff.models.official import OfficialPartsNet
    from globaldiff.training import train

    from ..configs import FAST, compose_config

    clone = write_official_clone(tmp_path / "GlobalDiff")
    cfg = compose_config(
        tmp_path,
        ["model=official_small", "model/face=official", "vae_ckpt_path=official",
         f"official.repo={clone}", *[f"+model.face.{k}={v}" for k, v in SMALL_FACE.items()],
         *FAST, "task.render_clip=false"],
    )  # fmt: skip
    result = train(cfg)
    assert json.loads((tmp_path / "run" / "results.json").read_text())["splits"]["test"]["fgd"] > 0
    metrics = result["metrics"]
    assert metrics["train/loss_latent"] > 0 and "train/loss_face" not in metrics
    module = GlobalDiffModule.load_for_sampling(result["last_ckpt"], map_location="cpu")
    assert isinstance(module.network, OfficialPartsNet) and isinstance(module.ema, OfficialPartsNet)
    assert module.hparams.network_architecture == "official"
    assert module.hparams.face_architecture == "official"
    assert isinstance(module.face, OfficialFaceModel)
    assert not any(p.requires_grad for p in module.face.parameters())
    released = OfficialFaceModel(audio_dim=LIBROSA_DIM, **SMALL_FACE)
    with zipfile.ZipFile(clone / RELEASED_FILES["face"]) as archive:
        released.load_state_dict(torch.load(io.BytesIO(archive.read("best.pt")), weights_only=True))
    for name, value in released.state_dict().items():  # saved as released, never trained
        torch.testing.assert_close(module.face.state_dict()[name], value)
    audio = torch.randn(1, 75, LIBROSA_DIM)
    out = module.generate(audio, torch.tensor([2]), window=60)
    # the expressions are the face model's raw output on the raw features, in eval mode (the
    # first window's frames before the next window fades in)
    assert out["motion"].shape == (1, 75, 333) and out["expressions"].shape == (1, 75, 100)
    module.train()
    assert not module.face.training  # frozen, as the official training keeps it
    with torch.no_grad():
        torch.testing.assert_close(
            out["expressions"][:, :52], module.face(audio[:, :60], torch.tensor([2]))[:, :52]
        )


def test_official_face_model_refuses_audio_of_another_width(tmp_path):
    from globaldiff.models.official import load_official_face_model

    clone = write_official_clone(tmp_path / "GlobalDiff", audio_dim=1024)
    with pytest.raises(
        ValueError, match=r"trained on 1024-d audio features .*audio=wavlm.* have 67"
    ):
        load_official_face_model(repo=clone, audio_dim=67, **SMALL_FACE)


def test_official_vaes_refuse_local_rotations():
    from globaldiff.lightning.globaldiff_module import GlobalDiffModule
    from globaldiff.models.official import OfficialPartsNet

    with pytest.raises(ValueError, match="official VAEs .* global rotations"):
        GlobalDiffModule(
            network=OfficialPartsNet(audio_dim=8, width=96, depth=1, expression_dim=0),
            representation="local", vae_ckpt_path="official",
        )  # fmt: skip


def test_the_official_6d_form_is_the_first_two_rows():
    """What an official checkpoint and the official VAEs read: ``Util.matrix_to_rotation_6d``,
    ``matrix[..., :2, :]`` flattened, where the project's 6D is the first two columns."""
    from globaldiff.kinematics import matrix_to_rot6d, random_rotation_matrix
    from globaldiff.models.official import official_frames

    rotations = random_rotation_matrix(4, 55, generator=torch.Generator().manual_seed(0))
    frames = torch.cat((matrix_to_rot6d(rotations).flatten(-2), torch.randn(4, 3)), dim=-1)
    rows = rotations[..., :2, :].reshape(4, 55 * 6)
    converted = official_frames(frames)
    torch.testing.assert_close(converted[..., :330], rows, atol=1e-6, rtol=0)
    torch.testing.assert_close(converted[..., 330:], frames[..., 330:])
    torch.testing.assert_close(official_frames(converted), frames, atol=1e-6, rtol=0)


def test_a_checkpoint_of_the_official_script_loads_for_sampling(tmp_path):
    """``epoch_<N>`` (a bare state dict) loads into the official network at its own size, with
    the released face model found beside it, raw audio, raw frames in the official 6D form, no
    EMA and the official sampler; its windows are the network's own samples, converted."""
    from globaldiff.lightning.globaldiff_module import GlobalDiffModule
    from globaldiff.models.official import OfficialPartsNet, official_frames

    from ..official_files import write_official_checkpoint

    clone = write_official_clone(tmp_path / "GlobalDiff", face={})
    path = write_official_checkpoint(clone, width=96, depth=1)
    module = GlobalDiffModule.load_for_sampling(path, {"smoothing_window": 0})
    net = module.network
    assert isinstance(net, OfficialPartsNet) and net.config["width"] == 96
    assert module.ema is None and isinstance(module.face, OfficialFaceModel)
    hparams = module.hparams
    assert (hparams.rotation_convention, hparams.motion_normalization) == ("rows", "none")
    assert hparams.audio_normalization == "none" and hparams.smoothing_window == 0
    assert module.flow.config["solver"] == "reinterpolate" and module.flow.seed_blend == 0.5
    audio, speaker = torch.randn(1, 60, LIBROSA_DIM), torch.tensor([2])
    seed = module.generate(audio, speaker, window=60)["motion"][:, :8]  # a valid raw seed
    out = module.generate(audio, speaker, seed_motion=seed, window=60, seed=3)
    # the same window by hand: the official frames in, the network's sample, converted back
    with torch.no_grad():
        expressions = module.face(audio, speaker)
        x0 = torch.randn((1, 60, 333), generator=torch.Generator().manual_seed(3))
        condition = net.condition(audio, speaker, official_frames(seed), expressions=expressions)
        x1 = module.flow.sample(
            lambda x_t, t: net.denoise(x_t, t, condition), (1, 60, 333),
            seed=official_frames(seed), x0=x0,
        )  # fmt: skip
    torch.testing.assert_close(out["motion"], official_frames(x1), atol=1e-4, rtol=1e-4)


def test_an_official_checkpoint_without_its_face_model_is_one_line(tmp_path):
    from globaldiff.lightning.globaldiff_module import GlobalDiffModule

    from ..official_files import write_official_checkpoint

    path = write_official_checkpoint(tmp_path / "alone")
    with pytest.raises(ValueError, match=r"epoch_19 is an official checkpoint .* official.face="):
        GlobalDiffModule.load_for_sampling(path)
