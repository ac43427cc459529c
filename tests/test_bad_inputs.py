"""Every row of the bad-input table (docs/bad-inputs.md): the input a user can get wrong, and the one clear
message it gets. ``CASES`` and the table of docs/bad-inputs.md list the same cases (checked below)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import soundfile
import torch

from globaldiff.data import (
    LibrosaFeatures,
    PretrainedSpeechFeatures,
    build_cache,
    check_recording,
    load_beat2_motion,
    select_recordings,
)
from globaldiff.generation import SpeechToMotion, find_audio_files
from globaldiff.kinematics import Skeleton
from globaldiff.representation import MotionRepresentation

from .data.conftest import write_recording, write_split

BAD_INPUTS_DOC = Path(__file__).resolve().parents[1] / "docs" / "bad-inputs.md"


def corpus(tmp: Path, rows=(("1_a_0_1_1", "train"),), **fields) -> Path:
    root = tmp / "beat_english_v2.0.0"
    for k, (recording_id, _) in enumerate(rows):
        write_recording(root, recording_id, 90, seed=k, **(fields if k == 0 else {}))
    write_split(root, list(rows))
    return root


def npz(tmp: Path, **fields) -> Path:
    return corpus(tmp, **fields) / "smplxflame_30" / "1_a_0_1_1.npz"


def speech(path: Path, seconds: float, amplitude: float = 0.3) -> Path:
    t = np.arange(round(seconds * 16_000)) / 16_000
    soundfile.write(path, amplitude * np.sin(2 * np.pi * 150 * t), 16_000)
    return path


def _bad_split_header(tmp):
    root = corpus(tmp)
    (root / "train_test_split.csv").write_text("name,split\n1_a_0_1_1,train\n")
    return lambda: select_recordings(root)


def _mismatched_audio(tmp):
    root = corpus(tmp, rows=(("1_a_0_1_1", "train"),))
    write_recording(root, "1_a_0_1_1", 90, seed=0, audio_seconds=6.0)
    return lambda: check_recording(select_recordings(root)[0])


def _missing_wav(tmp):
    root = corpus(tmp)
    (root / "wave16k" / "1_a_0_1_1.wav").unlink()
    return lambda: check_recording(select_recordings(root)[0])


def _missing_rest_joints(tmp):
    root = corpus(tmp, rows=(("1_a_0_1_1", "train"), ("2_b_0_1_1", "test")))
    return lambda: build_cache(
        tmp / "cache", select_recordings(root), MotionRepresentation(), LibrosaFeatures(),
        {1: Skeleton.smplx().rest_joints.numpy()}, rest_joint_source="table.npz", progress=False,
    )  # fmt: skip


def _same_names(tmp: Path) -> list[Path]:
    (tmp / "other").mkdir()
    return [speech(tmp / "x.wav", 1.0), speech(tmp / "other" / "x.wav", 1.0)]


def _garbage(path: Path) -> Path:
    path.write_bytes(b"this is not what it claims to be" * 32)
    return path


# case -> (make the bad input under a temporary folder and return the call that must fail,
#          the message it must give)
DATA_CASES = {
    "corpus root missing": (
        lambda tmp: lambda: select_recordings(tmp / "nowhere"),
        "BEAT2 root not found",
    ),
    "not a corpus root": (
        lambda tmp: lambda: select_recordings(tmp),
        r"is not a BEAT2 corpus root: missing",
    ),
    "split file header": (_bad_split_header, r"the first line must be the header 'id,type'"),
    "unknown split type": (
        lambda tmp: lambda: select_recordings(corpus(tmp, rows=(("1_a_0_1_1", "dev"),))),
        r"unknown split type 'dev' for 1_a_0_1_1",
    ),
    "recording listed twice": (
        lambda tmp: (
            lambda: select_recordings(
                corpus(tmp, rows=(("1_a_0_1_1", "train"), ("1_a_0_1_1", "test")))
            )
        ),
        "1_a_0_1_1 is listed twice",
    ),
    "empty selection": (
        lambda tmp: lambda: select_recordings(corpus(tmp), speakers=[9]),
        r"no recordings in .* for speakers=\[9\].*the corpus has speakers \[1\]",
    ),
    "motion file missing": (
        lambda tmp: lambda: load_beat2_motion(tmp / "x.npz"),
        "BEAT2 motion file not found",
    ),
    "motion file unreadable": (
        lambda tmp: lambda: load_beat2_motion(_garbage(tmp / "x.npz")),
        r"cannot read .*x.npz as an npz file",
    ),
    "motion keys missing": (
        lambda tmp: lambda: load_beat2_motion(_strip(npz(tmp), "expressions")),
        r"missing keys \['expressions'\]",
    ),
    "motion shape": (
        lambda tmp: lambda: load_beat2_motion(npz(tmp, poses=np.zeros((90, 160), np.float32))),
        r"'poses' must have shape \(T, 165\), got \(90, 160\)",
    ),
    "NaN in motion": (
        lambda tmp: lambda: load_beat2_motion(npz(tmp, trans=np.full((90, 3), np.nan))),
        "'trans' contains NaN or infinite values",
    ),
    "frame rate": (
        lambda tmp: lambda: load_beat2_motion(npz(tmp, mocap_frame_rate=np.array(60))),
        r"mocap_frame_rate is 60 fps, expected 30; set data.resample_motion=true",
    ),
    "audio and motion lengths differ": (
        _mismatched_audio,
        r"audio lasts 6.00 s but 1_a_0_1_1.npz has 3.00 s of motion \(tolerance 1 s",
    ),
    "speech file missing": (_missing_wav, r"audio file not found: .*1_a_0_1_1.wav"),
    "rest joints missing a speaker": (
        _missing_rest_joints,
        r"no rest joints for speaker 2 \(2_b_0_1_1\) in table.npz",
    ),
    "WavLM extra or model missing": (
        lambda tmp: lambda: PretrainedSpeechFeatures(tmp / "wavlm"),
        r"pip install 'globaldiff\[wavlm\]'|no speech model at .*wavlm",
    ),
    "SMPL-X extra or model missing": (
        lambda tmp: lambda: Skeleton.from_smplx_model(tmp / "smplx"),
        r"pip install 'globaldiff\[smplx\]'|SMPL-X model not found at",
    ),
}


def _strip(path: Path, key: str) -> Path:
    with np.load(path) as data:
        fields = {k: data[k] for k in data.files if k != key}
    np.savez(path, **fields)
    return path


GENERATION_CASES = {
    "speech shorter than 1 s": (
        lambda tmp, g: lambda: g(speech(tmp / "s.wav", 0.5), 1),
        r"s.wav is 0.50 s long; give at least 1 s of speech",
    ),
    "silent speech": (
        lambda tmp, g: lambda: g(speech(tmp / "q.wav", 2.0, amplitude=0.0), 1),
        r"q.wav is silent \(peak -\d+ dBFS, below -50\)",
    ),
    "unreadable speech": (
        lambda tmp, g: lambda: g(_garbage(tmp / "j.wav"), 1),
        r"cannot read audio file .*j.wav",
    ),
    "speech file not found": (
        lambda tmp, g: lambda: g(tmp / "none.wav", 1),
        r"audio file not found: .*none.wav",
    ),
    "unknown speaker": (
        lambda tmp, g: lambda: g(speech(tmp / "a.wav", 1.0), 9),
        r"unknown speaker 9: this model was trained on speakers \[1, 2, 3, 4\]",
    ),
    "no audio in folder": (lambda tmp, g: lambda: find_audio_files(tmp), "no audio files in"),
    "two inputs with one name": (
        lambda tmp, g: (
            lambda: g.generate_files(
                [
                    speech(tmp / "x.wav", 1.0),
                    speech((tmp / "d").mkdir() or tmp / "d" / "x.wav", 1.0),
                ],
                1,
                tmp / "out",
            )
        ),
        r"several audio files share the names \['x'\]",
    ),
    "generator checkpoint missing": (
        lambda tmp, g: lambda: SpeechToMotion.from_checkpoint(tmp / "c.ckpt"),
        "generator checkpoint not found",
    ),
    "not a generator checkpoint": (
        lambda tmp, g: lambda: SpeechToMotion.from_checkpoint(_garbage(tmp / "c.ckpt")),
        r"cannot load .*c.ckpt as a GlobalDiff generator",
    ),
}


def _prediction_dir(tmp: Path, frames: int = 90, ids=("1_a_0_1_1",), **fields) -> Path:
    """A folder of motion files named after the recordings ``ids``."""
    folder = tmp / "pred"
    folder.mkdir(exist_ok=True)
    for recording_id in ids:
        arrays = {"poses": np.zeros((frames, 165), np.float32), **fields}
        np.savez(folder / f"{recording_id}.npz", **arrays)
    return folder


def _score(tmp: Path, recordings: list[dict]):
    from types import SimpleNamespace

    from globaldiff.evaluation import score_motion_files

    return lambda: score_motion_files(
        tmp / "pred", recordings, MotionRepresentation(), SimpleNamespace(fps=30.0, sources={})
    )


def _recordings(ids=("1_a_0_1_1",), frames: int = 90) -> list[dict]:
    import torch

    return [{"id": i, "motion": torch.zeros(frames, 333)} for i in ids]


def _eval_request(**keys):
    from omegaconf import OmegaConf

    from globaldiff.cli.eval import _check_request

    cfg = OmegaConf.create({"ckpt_path": None, "pred_dir": None, "split": "val", **keys})
    return lambda: _check_request(cfg)


def _generate_request(tmp: Path):
    from omegaconf import OmegaConf

    from globaldiff.cli.generate import _check_required

    cfg = OmegaConf.create({"ckpt_path": str(tmp / "c.ckpt"), "speech_path": "???", "speaker": 2})
    return lambda: _check_required(cfg)


def _mean_speeds(tmp: Path):
    from types import SimpleNamespace

    from globaldiff.evaluation import resolve_mean_speed

    root = corpus(tmp)
    return lambda: resolve_mean_speed("auto", SimpleNamespace(root=root, rest_joints_path=None))


def _emage_file(tmp, content: str):
    """A would-be AESKConv_240_100.bin: missing, an LFS pointer, another network's state dict."""
    from globaldiff.models.emage_evaluator import load_emage_encoder

    from .metrics.emage_weights import write_seeded_file

    path = tmp / "AESKConv_240_100.bin"
    if content == "pointer":
        path.write_text("version https://git-lfs.github.com/spec/v1\noid sha256:0\nsize 1\n")
    elif content == "other":
        state = write_seeded_file(path)
        state["encoder.layers.0.0.residual.0.weight"] = torch.zeros(330, 330, 3)
        torch.save({"model_state": state}, path)
    return lambda: load_emage_encoder(path)


def _damaged_ruler(tmp):
    import shutil

    import globaldiff.rulers as rulers

    copy = tmp / "rulers"
    shutil.copytree(rulers.RULER_DIR, copy, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    name = next(iter(rulers._manifest()["files"]))
    data = bytearray((copy / name).read_bytes())
    data[100] ^= 1
    (copy / name).write_bytes(bytes(data))
    entry = rulers._manifest()["files"][name]

    def call():
        saved = rulers.RULER_DIR, rulers.MANIFEST
        rulers.RULER_DIR, rulers.MANIFEST = copy, copy / "manifest.json"
        try:
            rulers.shipped(entry["name"], entry["key_digest"])
        finally:
            rulers.RULER_DIR, rulers.MANIFEST = saved

    return call


def _official_release(tmp: Path, what: str):
    from globaldiff.lightning import GlobalDiffModule
    from globaldiff.models.official import load_official_face_model, released_file

    from .official_files import write_official_checkpoint, write_official_clone

    if what == "unset":
        return lambda: released_file("masked_vae2")
    if what == "absent":
        return lambda: load_official_face_model(repo=tmp / "clone-without-lfs")
    if what == "audio":
        clone = write_official_clone(tmp / "GlobalDiff", audio_dim=1024)
        return lambda: load_official_face_model(repo=clone, audio_dim=67)
    checkpoint = write_official_checkpoint(tmp / "alone")  # no face model beside it
    return lambda: GlobalDiffModule.load_for_sampling(checkpoint)


EVALUATION_CASES = {
    "official file not given": (
        lambda tmp: _official_release(tmp, "unset"),
        r"the official masked_vae2 file is needed but neither official\.repo=<a clone of github "
        r"Xiangyue-Zhang/GlobalDiff> nor official\.masked_vae2=<path to best\.pt> is set",
    ),
    "official file absent": (
        lambda tmp: _official_release(tmp, "absent"),
        r"official face file not found: .*clone-without-lfs/Scripts/FM/ckpt/split/"
        r"SimpleSpeechModel/best\.zip \(in a clone of the official repository it is .*; set "
        r"official\.repo or official\.face\)",
    ),
    "official face model on other audio": (
        lambda tmp: _official_release(tmp, "audio"),
        r"best\.zip was trained on 1024-d audio features \(WavLM-large: audio=wavlm .*\), this "
        r"run's have 67",
    ),
    "official checkpoint without its face model": (
        lambda tmp: _official_release(tmp, "alone"),
        r"epoch_19 is an official checkpoint whose network reads the official face model's "
        r"expressions, which were not found beside it: give official\.face=",
    ),
    "EMAGE evaluator missing": (
        lambda tmp: _emage_file(tmp, "missing"),
        r"EMAGE evaluator not found: .*AESKConv_240_100\.bin\. AESKConv_240_100\.bin ships in "
        r"BEAT2's beat_english_v2\.0\.0/weights/ folder, .* metrics\.emage_evaluator_path=<file>",
    ),
    "EMAGE evaluator not a state dict": (
        lambda tmp: _emage_file(tmp, "pointer"),
        r"AESKConv_240_100\.bin is not a PyTorch state dict \(UnpicklingError: .*ships in",
    ),
    "EMAGE evaluator of another network": (
        lambda tmp: _emage_file(tmp, "other"),
        r"does not fit EMAGE's AESKConv_240_100 encoder: encoder\.layers\.0\.0\.residual\.0\."
        r"weight: \(330, 330, 3\) in the file, \(330, 330, 4\) expected",
    ),
    "shipped ruler damaged": (
        _damaged_ruler,
        r"the shipped \w+ .*\.pt does not match its sha256 in .*manifest\.json: reinstall globaldiff",
    ),
    "nothing to evaluate": (
        lambda tmp: _eval_request(),
        r"give ckpt_path= or pred_dir= \(what to score\), e\.g\. globaldiff-eval ckpt_path=",
    ),
    "generation without speech": (
        _generate_request,
        r"missing audio= \(a speech file or folder\), e\.g\. globaldiff-generate ",
    ),
    "prediction folder missing": (
        lambda tmp: lambda: _score(tmp, _recordings())(),
        r"prediction folder not found: .*pred \(pred_dir=\)",
    ),
    "prediction missing for a recording": (
        lambda tmp: (_prediction_dir(tmp), _score(tmp, _recordings(("1_a_0_1_1", "2_b_0_1_1"))))[1],
        r"no prediction for 1 of 2 recordings \['2_b_0_1_1'\] \(expected <id>\.npz, res_<id>\.npz",
    ),
    "prediction too short": (
        lambda tmp: (_prediction_dir(tmp, frames=60), _score(tmp, _recordings()))[1],
        r"predictions cover less than 90% of their recordings \(share of frames\): "
        r"\{'1_a_0_1_1': 0\.667\}",
    ),
    "prediction shape": (
        lambda tmp: (_prediction_dir(tmp, trans=np.zeros((90, 2))), _score(tmp, _recordings()))[1],
        r"1_a_0_1_1\.npz: 'trans' must have shape \(90, 3\), got \(90, 2\)",
    ),
    "BEAT2 mean speeds missing": (
        _mean_speeds,
        r"BEAT2's per-joint mean speeds \(mean_vel_smplxflame_30\.npy, from PantoMatrix "
        r"emage_evaltools\) not found in .*: set metrics\.mean_speed=",
    ),
    "unknown metrics protocol": (
        lambda tmp: (
            lambda: __import__("globaldiff.evaluation").evaluation.MetricSettings(protocol="emage")
        ),
        r"unknown metrics protocol 'emage': choose one of \['beat2', 'strict'\]",
    ),
    "unknown sampling setting": (
        lambda tmp: (
            lambda: __import__("globaldiff.lightning").lightning.GlobalDiffModule.load_for_sampling(
                tmp / "c.ckpt", {"smoothing": 7}
            )
        ),
        r"unknown sampling settings \['smoothing'\]: choose among \['join', 'seed_blend', ",
    ),
    "unknown solver": (
        lambda tmp: lambda: __import__("globaldiff.flow").flow.FlowMatching(solver="rk4"),
        r"solver must be one of \('reinterpolate', 'midpoint', 'euler'\), got 'rk4'",
    ),
    "expression input without a face branch": (
        lambda tmp: (
            lambda: __import__("globaldiff.lightning").lightning.GlobalDiffModule(
                __import__("globaldiff.models").models.TwoStreamFlowNet(
                    8, width=16, depth=1, heads=2
                ),
                None,
                __import__("globaldiff.losses").losses.ConstraintLosses(latent=0),
            )
        ),
        r"the network takes 100 face expression channels per frame .*: give it a face branch "
        r"with expression_dim=100 \(model\.face\), or set model\.generator\.expression_dim=0",
    ),
}


@pytest.mark.parametrize("case", list(EVALUATION_CASES))
def test_evaluation_input(case, tmp_path):
    make, message = EVALUATION_CASES[case]
    call = make(tmp_path)
    with pytest.raises((ValueError, FileNotFoundError)) as error:
        call()
    assert re.search(message, str(error.value)), str(error.value)


@pytest.mark.parametrize("case", list(DATA_CASES))
def test_data_input(case, tmp_path):
    make, message = DATA_CASES[case]
    call = make(tmp_path)
    with pytest.raises((ValueError, FileNotFoundError, KeyError, ImportError)) as error:
        call()
    assert re.search(message, str(error.value)), str(error.value)


@pytest.fixture(scope="module")
def generator(generator_ckpt) -> SpeechToMotion:
    return SpeechToMotion.from_checkpoint(generator_ckpt)


@pytest.mark.parametrize("case", list(GENERATION_CASES))
def test_generation_input(case, tmp_path, generator):
    make, message = GENERATION_CASES[case]
    call = make(tmp_path, generator)
    with pytest.raises((ValueError, FileNotFoundError)) as error:
        call()
    assert re.search(message, str(error.value)), str(error.value)
    assert not (tmp_path / "out").exists()  # nothing half-written


def test_the_docs_table_lists_exactly_these_cases():
    section = BAD_INPUTS_DOC.read_text()
    rows = [line.split("|")[1].strip() for line in section.splitlines() if line.startswith("| ")]
    listed = [r for r in rows if r not in ("input",)]
    assert sorted(listed) == sorted([*DATA_CASES, *GENERATION_CASES, *EVALUATION_CASES])
