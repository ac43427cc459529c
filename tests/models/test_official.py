"""The ported official network against the reference's outputs (``tests/fixtures/official``,
made outside the project by ``make_network_fixture.py``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from globaldiff.models.official import (
    BODY_CHANNELS,
    HAND_CHANNELS,
    OfficialPartsNet,
    load_official_state_dict,
)

from ..metrics.emage_weights import seeded_state

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "official" / "network.npz"


@pytest.fixture(scope="module")
def reference():
    with np.load(FIXTURE) as data:
        return {k: data[k] for k in data.files} | {"meta": json.loads(str(data["meta"]))}


def _seeded_net(meta) -> OfficialPartsNet:
    built = meta["constructor"]
    net = OfficialPartsNet(width=built["hidden_size"], depth=built["num_layers"]).eval()
    state = seeded_state(meta["layout"], meta["seed"], {})
    state["pos_enc.penc.inv_freq"] = torch.zeros(
        built["hidden_size"] // 2
    )  # the reference's buffer
    load_official_state_dict(net, state, "the fixture")
    return net


def test_the_parts_are_the_references(reference):
    parts = reference["meta"]["part_channels"]
    assert parts["hand"] == HAND_CHANNELS
    assert parts["upper"] + parts["lower"] + parts["face_joints"] == BODY_CHANNELS
    assert sorted(HAND_CHANNELS + BODY_CHANNELS) == list(range(333))


def test_outputs_match_the_reference(reference):
    net = _seeded_net(reference["meta"])
    tensors = {k: torch.from_numpy(reference[k]) for k in ("x_t", "audio", "seed", "expressions")}
    speaker = torch.from_numpy(reference["speaker"]).long()
    with torch.no_grad():
        for t, expected in zip(reference["times"], reference["outputs"], strict=True):
            out = net(
                tensors["x_t"], torch.full((2,), float(t)), tensors["audio"], speaker,
                tensors["seed"], expressions=tensors["expressions"],
            )  # fmt: skip
            np.testing.assert_allclose(out.numpy(), expected, atol=1e-5, rtol=1e-5)


def test_a_dropped_speaker_is_the_null_id(reference):
    net = _seeded_net(reference["meta"])
    args = [torch.from_numpy(reference[k]) for k in ("x_t",)]
    x_t = args[0]
    t = torch.full((2,), 0.5)
    audio, seed = torch.from_numpy(reference["audio"]), torch.from_numpy(reference["seed"])
    expressions = torch.from_numpy(reference["expressions"])
    with torch.no_grad():
        dropped = net(
            x_t, t, audio, torch.tensor([2, 5]), seed, torch.tensor([True, True]), expressions
        )
        null = net(x_t, t, audio, torch.tensor([0, 0]), seed, expressions=expressions)
    torch.testing.assert_close(dropped, null)


def test_a_mismatched_state_dict_is_named_and_nothing_is_loaded(reference):
    net = _seeded_net(reference["meta"])
    before = {k: v.clone() for k, v in net.state_dict().items()}
    wrong = OfficialPartsNet(width=192, depth=2).state_dict()
    with pytest.raises(
        ValueError,
        match=r"ckpt.pt does not fit the official .*in_hand.weight: "
        r"\(192, 180\) in the file, \(128, 180\) expected",
    ):
        load_official_state_dict(net, wrong, "ckpt.pt")
    for key, value in net.state_dict().items():
        torch.testing.assert_close(value, before[key])


def test_a_ddp_saved_state_dict_loads(reference):
    source = _seeded_net(reference["meta"])
    net = OfficialPartsNet(width=128, depth=2)
    load_official_state_dict(net, {f"module.{k}": v for k, v in source.state_dict().items()}, "x")
    for key, value in net.state_dict().items():
        torch.testing.assert_close(value, source.state_dict()[key])


SAMPLER_FIXTURE = FIXTURE.with_name("sampler.npz")


def test_the_sampler_follows_the_official_one_from_the_same_noise(reference):
    """Five re-interpolating steps with seed blending (``flow.solver=reinterpolate``,
    ``seed_blend=0.5``) from the reference's noise give the ``x1`` of the official test script's
    own sampling loop (run on the same seeded network outside the project). The official loop
    re-interpolates without the training path's ``sigma_min``, so the match is at
    ``sigma_min=0``; the default's 1e-3 moves ``x1`` by little more than that."""
    from globaldiff.flow import FlowMatching

    with np.load(SAMPLER_FIXTURE) as data:
        window = {k: torch.from_numpy(data[k]) for k in data.files if k != "meta"}
        assert json.loads(str(data["meta"]))["steps"] == 5
    net = _seeded_net(reference["meta"])
    with torch.no_grad():
        condition = net.condition(
            window["audio"], window["speaker"], window["seed"], expressions=window["expressions"]
        )

        def sample(sigma_min):
            flow = FlowMatching(
                sigma_min=sigma_min, steps=5, solver="reinterpolate", seed_blend=0.5
            )
            return flow.sample(
                lambda x_t, t: net.denoise(x_t, t, condition), tuple(window["noise"].shape),
                seed=window["seed"], x0=window["noise"],
            )  # fmt: skip

        x1 = sample(0.0)
        default = sample(1.0e-3)
    np.testing.assert_allclose(x1.numpy(), window["x1"].numpy(), atol=1e-5, rtol=1e-5)
    assert 0 < (default - x1).abs().max() < 1e-2


def test_paper_size_parameter_count():
    net = OfficialPartsNet()
    assert sum(p.numel() for p in net.parameters()) == 43_081_293  # the reference's, counted there


def test_model_official_trains_at_paper_width(tmp_path):
    from globaldiff.training import train

    from ..configs import FAST, compose_config

    cfg = compose_config(
        tmp_path,
        ["task=generator", "model=official", "loss.latent=0", *FAST, "trainer.max_steps=2",
         "data.batch_size=2", "trainer.val_check_interval=2"],
    )  # fmt: skip
    result = train(cfg)
    assert all(v == v for v in result["metrics"].values())  # finite: NonFiniteGuard would stop it
    assert result["metrics"]["train/loss"] > 0


def test_model_official_small_is_the_official_network_at_small_size():
    """model=official_small: the authors' blocks at model=small's budget (width, depth, heads,
    face branch, VAE and evaluator), the network row of the synthetic ablation."""
    from hydra.utils import instantiate

    from globaldiff.config import compose_group

    small, official = compose_group("model", "small"), compose_group("model", "official_small")
    assert official.generator._target_ == "globaldiff.models.official.OfficialPartsNet"
    for key in ("width", "depth", "heads"):
        assert official.generator[key] == small.generator[key]
    assert (official.face, official.vae, official.evaluator) == (
        small.face,
        small.vae,
        small.evaluator,
    )
    net, reference = instantiate(official.generator, 67), instantiate(small.generator, 67)
    assert isinstance(net, OfficialPartsNet)
    count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert 0.9 < count(net) / count(reference) < 1.1  # 1.90 M against 1.97 M


FACE_FIXTURE = FIXTURE.with_name("face.npz")


@pytest.mark.parametrize("packed", ["best.pt", "best.zip"])
def test_the_face_model_matches_the_reference_from_its_released_file(tmp_path, packed):
    """SimpleSpeechModel: seeded weights in the reference's layout, written as the release has
    them (best.zip holding best.pt) and read by the loader a user's file goes through."""
    import zipfile

    from globaldiff.models.official import load_official_face_model

    with np.load(FACE_FIXTURE) as data:
        reference = {k: data[k] for k in data.files}
    meta = json.loads(str(reference["meta"]))
    state = seeded_state(meta["layout"], meta["seed"], {})
    state["pos_enc.penc.inv_freq"] = torch.zeros(32)  # the reference's buffer, ignored
    torch.save(state, tmp_path / "best.pt")
    path = tmp_path / "best.pt"
    if packed == "best.zip":
        path = tmp_path / "best.zip"
        with zipfile.ZipFile(path, "w") as archive:
            archive.write(tmp_path / "best.pt", "best.pt")
    model = load_official_face_model(path, width=meta["constructor"]["feature_dim"])
    assert not any(p.requires_grad for p in model.parameters()) and not model.training
    with torch.no_grad():
        out = model(torch.from_numpy(reference["audio"]), torch.from_numpy(reference["speaker"]))
    np.testing.assert_allclose(out.numpy(), reference["expressions"], atol=1e-5, rtol=1e-5)


def test_a_bad_face_model_file_is_one_line(tmp_path):
    from globaldiff.models.official import load_official_face_model

    with pytest.raises(
        FileNotFoundError, match="official face file not found: .*best.zip .*SimpleSpeechModel"
    ):
        load_official_face_model(tmp_path / "best.zip")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match="cannot read .*junk.pt as the official face model"):
        load_official_face_model(tmp_path / "junk.pt")
    torch.save(OfficialPartsNet(width=128, depth=1).state_dict(), tmp_path / "net.pt")
    with pytest.raises(
        ValueError,
        match=r"net.pt does not fit the official SimpleSpeechModel "
        r"\(width 512, 4 decoder layers\): missing transformer_",
    ):
        load_official_face_model(tmp_path / "net.pt")


VAE_FIXTURE = FIXTURE.with_name("vae.npz")


def _positive_variances(state):
    # as make_network_fixture.py: BatchNorm variances drawn like biases made positive
    return {k: (v.abs() + 0.5 if k.endswith("running_var") else v) for k, v in state.items()}


@pytest.mark.parametrize(("name", "pools"), [("vae2", 1), ("vae3", 2)])
def test_the_vae_encoders_match_the_reference_from_a_released_file(tmp_path, name, pools):
    """MaskedVAE2 / MaskedVAE3: the means and log-variances of encode(), as the official L_m
    reads them, from a best.pt in the reference's layout (decoder and all)."""
    from globaldiff.models.official import load_official_vae_encoder

    with np.load(VAE_FIXTURE) as data:
        reference = {k: data[k] for k in data.files}
    meta = json.loads(str(reference["meta"]))[name]
    state = _positive_variances(seeded_state(meta["layout"], meta["seed"], {}))
    for key in [k for k in state if k.endswith("running_var")]:
        state[key.replace("running_var", "num_batches_tracked")] = torch.tensor(0)
    state["E.pe.penc.inv_freq"] = torch.zeros(128)  # the reference's buffer, ignored
    assert any(k.startswith("D.") for k in state)  # the decoder is in the file, and skipped
    torch.save(state, tmp_path / "best.pt")
    encoder = load_official_vae_encoder(tmp_path / "best.pt", pools=pools)
    assert not encoder.training and not any(p.requires_grad for p in encoder.parameters())
    with torch.no_grad():
        mean, logvar = encoder(torch.from_numpy(reference["frames"]))
    np.testing.assert_allclose(mean.numpy(), reference[f"{name}_mean"], atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(logvar.numpy(), reference[f"{name}_logvar"], atol=1e-5, rtol=1e-5)
    # the other VAE's file is refused, naming a mismatched tensor
    with pytest.raises(ValueError, match=r"best.pt does not fit the official MaskedVAE"):
        load_official_vae_encoder(tmp_path / "best.pt", pools=3 - pools)
