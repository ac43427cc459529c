"""The synthetic BEAT2 corpus: layout and dtypes of the real data, determinism, plausible bodies,
gestures and face in sync with the audio, per-speaker style, no constant rotation channel, large
val/test splits with ``eval_minutes``, atomic writing, argument checks."""

from __future__ import annotations

import csv
import math
import re
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
import torch
from scipy.signal import argrelextrema
from scipy.stats import spearmanr

from globaldiff.data import load_beat2_motion, synthetic
from globaldiff.data.synthetic import (
    minimum_eval_minutes,
    minimum_minutes,
    speaker_rest_joints,
    speaker_style,
    write_synthetic_beat2,
)
from globaldiff.kinematics import (
    SMPLX_FINGERTIPS,
    SMPLX_JOINT_GROUPS,
    SMPLX_JOINT_NAMES,
    Skeleton,
    axis_angle_to_matrix,
    load_rest_joint_table,
    matrix_to_rot6d,
)
from globaldiff.utils.librosa_import import import_librosa

SPEAKERS, MINUTES, SEED = 2, 1.5, 0
# The datamodule's default corpus (conf/data/synthetic.yaml): 4 speakers, 6 minutes, seed 0.
EVAL_MINUTES = 4.0
ID_PATTERN = re.compile(r"^(\d+)_([a-z]+)_0_(\d+)_\3$")
# Keys, dtypes and shapes of a real BEAT2 smplxflame_30 npz (T = number of frames).
EXPECTED_FIELDS = {
    "betas": (np.float32, (300,)),
    "poses": (np.float32, ("T", 165)),
    "expressions": (np.float64, ("T", 100)),
    "trans": (np.float64, ("T", 3)),
    "model": (np.dtype("<U9"), ()),
    "gender": (np.dtype("<U7"), ()),
    "mocap_frame_rate": (np.int32, ()),
}
UPPER_BODY = list(SMPLX_JOINT_GROUPS["upper_body"])
LEFT_WRIST, RIGHT_WRIST, LEFT_SHOULDER, RIGHT_SHOULDER, SPINE3 = 20, 21, 16, 17, 9
FOOT_JOINTS, TORSO_JOINTS = [7, 8, 10, 11], [0, 3, 6, 9]


# ---------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synthetic") / "beat_english_v2.0.0"
    returned = write_synthetic_beat2(
        root, speakers=SPEAKERS, minutes=MINUTES, seed=SEED, progress=False
    )
    assert returned == root
    return root


@pytest.fixture(scope="module")
def eval_corpus(tmp_path_factory) -> Path:
    """The datamodule's default corpus: the default arguments with ``eval_minutes=4``."""
    root = tmp_path_factory.mktemp("synthetic_eval") / "beat_english_v2.0.0"
    return write_synthetic_beat2(root, eval_minutes=EVAL_MINUTES, progress=False)


@pytest.fixture(scope="module")
def splits(corpus) -> dict[str, str]:
    with open(corpus / "train_test_split.csv", newline="") as handle:
        return {row["id"]: row["type"] for row in csv.DictReader(handle)}


@pytest.fixture(scope="module")
def recordings(corpus, splits) -> dict[str, dict]:
    """Per id: npz fields, waveform, speaker and joint positions ``(T, 55, 3)`` in metres."""
    table = load_rest_joint_table(corpus / "rest_joint_position_by_speaker.npz")
    loaded = {}
    for recording_id in splits:
        speaker = int(recording_id.split("_")[0])
        with np.load(corpus / "smplxflame_30" / f"{recording_id}.npz") as data:
            fields = {key: data[key] for key in data.files}
        wave, rate = sf.read(corpus / "wave16k" / f"{recording_id}.wav", dtype="float32")
        assert rate == 16000
        skeleton = Skeleton.smplx(torch.from_numpy(table[speaker]).double())
        poses = torch.from_numpy(fields["poses"]).double().reshape(-1, 55, 3)
        positions = skeleton.positions_from_local(
            axis_angle_to_matrix(poses), torch.from_numpy(fields["trans"])
        )
        loaded[recording_id] = {
            "fields": fields,
            "wave": wave,
            "speaker": speaker,
            "positions": positions.numpy(),
        }
    return loaded


# ---------------------------------------------------------------------------------------- helpers
def _frame_rms(wave: np.ndarray, num_frames: int) -> np.ndarray:
    """Audio RMS per 30 fps motion frame, ``(T,)``."""
    bounds = np.arange(num_frames) * 1600 // 3
    counts = np.diff(np.append(bounds, len(wave)))
    return np.sqrt(np.add.reduceat(wave.astype(np.float64) ** 2, bounds) / counts)


def _motion_beats(positions: np.ndarray) -> np.ndarray:
    """Times (s) of the local minima of mean upper-body joint speed, the usual motion beats."""
    speed = np.linalg.norm(np.diff(positions[:, UPPER_BODY], axis=0), axis=-1).mean(axis=1)
    return (argrelextrema(speed, np.less, order=7)[0] + 0.5) / 30


def _beat_align(onsets: np.ndarray, beats: np.ndarray, sigma: float) -> float:
    """BeatAlign-like score: mean over audio onsets of exp(-d^2 / 2 sigma^2), d = distance to the
    nearest motion beat."""
    distance = np.abs(onsets[:, None] - beats[None, :]).min(axis=1)
    return float(np.exp(-(distance**2) / (2 * sigma**2)).mean())


def _read_splits(root: Path) -> dict[str, str]:
    with open(root / "train_test_split.csv", newline="") as handle:
        return {row["id"]: row["type"] for row in csv.DictReader(handle)}


def _local_rot6d(poses: np.ndarray) -> np.ndarray:
    """Local 6D rotations ``(T, 330)`` (first two columns of each joint's rotation relative to its
    parent) of BEAT2 poses ``(T, 165)``."""
    matrices = axis_angle_to_matrix(torch.from_numpy(poses).double().reshape(-1, 55, 3))
    return matrix_to_rot6d(matrices).reshape(len(poses), 330).numpy()


def _file_bytes(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


# ---------------------------------------------------------------------------------------- layout
def test_layout_ids_and_splits(corpus, splits):
    assert sorted(p.name for p in corpus.iterdir()) == [
        "rest_joint_position_by_speaker.npz",
        "smplxflame_30",
        "train_test_split.csv",
        "wave16k",
    ]
    assert (corpus / "train_test_split.csv").read_text().splitlines()[0] == "id,type"
    assert {p.stem for p in (corpus / "smplxflame_30").glob("*.npz")} == set(splits)
    assert {p.stem for p in (corpus / "wave16k").glob("*.wav")} == set(splits)
    assert len(list((corpus / "smplxflame_30").iterdir())) == len(splits)

    names, types_by_speaker = {}, defaultdict(list)
    for recording_id, split in splits.items():
        match = ID_PATTERN.match(recording_id)
        assert match, recording_id
        speaker = int(recording_id.split("_")[0])
        assert speaker == int(match.group(1))
        assert names.setdefault(speaker, match.group(2)) == match.group(2)  # one name per speaker
        types_by_speaker[speaker].append(split)
    assert sorted(names) == list(range(1, SPEAKERS + 1))
    assert len(set(names.values())) == SPEAKERS
    assert set(splits.values()) <= {"train", "val", "test", "additional"}
    for types in types_by_speaker.values():
        assert {"train", "val", "test"} <= set(types)
    additional = [i for i, split in splits.items() if split == "additional"]
    assert len(additional) == 1 and additional[0].startswith("1_")


def test_durations(corpus, splits, recordings):
    seconds = {i: r["fields"]["poses"].shape[0] / 30 for i, r in recordings.items()}
    assert sum(seconds.values()) == pytest.approx(MINUTES * 60, rel=0.1)
    assert all(synthetic.MIN_RECORDING_SECONDS <= s <= 40 for s in seconds.values())
    for speaker in range(1, SPEAKERS + 1):
        by_type = defaultdict(float)
        for recording_id, split in splits.items():
            if recording_id.startswith(f"{speaker}_"):
                by_type[split] += seconds[recording_id]
        assert by_type["train"] > by_type["val"] and by_type["train"] > by_type["test"]


def test_npz_keys_dtypes_and_reader(corpus, recordings):
    for recording_id, recording in recordings.items():
        fields = recording["fields"]
        num_frames = fields["poses"].shape[0]
        assert num_frames % 3 == 0
        assert set(fields) == set(EXPECTED_FIELDS)
        for key, (dtype, shape) in EXPECTED_FIELDS.items():
            assert fields[key].dtype == dtype, key
            assert fields[key].shape == tuple(num_frames if s == "T" else s for s in shape), key
        assert str(fields["model"]) == "smplx2020" and str(fields["gender"]) == "neutral"
        assert int(fields["mocap_frame_rate"]) == 30
        motion = load_beat2_motion(corpus / "smplxflame_30" / f"{recording_id}.npz")
        assert motion.num_frames == num_frames and motion.fps == 30


@pytest.mark.shared_data
def test_npz_matches_the_real_beat2_file(beat2_npz, corpus, recordings):
    with np.load(beat2_npz) as real:
        real_fields = {key: real[key] for key in real.files}
    for recording in recordings.values():
        fields = recording["fields"]
        assert set(fields) == set(real_fields)
        for key, value in real_fields.items():
            assert fields[key].dtype == value.dtype, key
            assert fields[key].shape[1:] == value.shape[1:], key
        for key in ("model", "gender", "mocap_frame_rate"):
            assert fields[key] == real_fields[key]
    real_wav = beat2_npz.parents[1] / "wave16k" / f"{beat2_npz.stem}.wav"
    ours = sf.info(next((corpus / "wave16k").glob("*.wav")))
    theirs = sf.info(real_wav)
    assert (ours.format, ours.subtype, ours.samplerate, ours.channels) == (
        theirs.format,
        theirs.subtype,
        theirs.samplerate,
        theirs.channels,
    )
    # Same standing height convention as the real data (trans y ~ 1.3 m, feet on the floor).
    assert abs(recordings[next(iter(recordings))]["fields"]["trans"][:, 1].mean() - 1.3) < 0.15


def test_audio_format_and_duration(corpus, recordings):
    for recording_id, recording in recordings.items():
        info = sf.info(corpus / "wave16k" / f"{recording_id}.wav")
        assert (info.samplerate, info.channels, info.subtype) == (16000, 1, "FLOAT")
        num_frames = recording["fields"]["poses"].shape[0]
        assert info.frames * 30 == num_frames * 16000  # exactly T / 30 seconds
        peak = np.abs(recording["wave"]).max()
        assert 0.25 <= peak <= 0.75 and np.isfinite(recording["wave"]).all()


def test_rest_joint_table(corpus, recordings):
    table = load_rest_joint_table(corpus / "rest_joint_position_by_speaker.npz")
    assert sorted(table) == list(range(1, SPEAKERS + 1))
    neutral = Skeleton.smplx().rest_joints.double().numpy()
    neutral_height = neutral[15, 1] - neutral[10, 1]
    heights = []
    for joints in table.values():
        assert joints.shape == (55, 3) and joints.dtype == np.float32
        scale = (joints[15, 1] - joints[10, 1]) / neutral_height
        assert 0.92 <= scale <= 1.08
        np.testing.assert_allclose(joints[0], neutral[0], atol=1e-6)  # scaled about the pelvis
        heights.append(scale)
    assert len(set(np.round(heights, 4))) == SPEAKERS
    for recording in recordings.values():  # standing height matches the speaker's legs
        joints = table[recording["speaker"]]
        assert recording["fields"]["trans"][:, 1].mean() == pytest.approx(
            -joints[FOOT_JOINTS, 1].min(), abs=0.01
        )


# ---------------------------------------------------------------------------------------- determinism
def test_same_seed_gives_identical_files_other_seed_differs(corpus, recordings, tmp_path):
    again = write_synthetic_beat2(
        tmp_path / "again", speakers=SPEAKERS, minutes=MINUTES, seed=SEED, progress=False
    )
    assert _file_bytes(again) == _file_bytes(corpus)
    other = write_synthetic_beat2(
        tmp_path / "other", speakers=SPEAKERS, minutes=MINUTES, seed=SEED + 1, progress=False
    )
    for recording_id, recording in recordings.items():
        path = other / "smplxflame_30" / f"{recording_id}.npz"
        if path.exists():
            with np.load(path) as data:
                poses = data["poses"]
            assert poses.shape != recording["fields"]["poses"].shape or not np.array_equal(
                poses, recording["fields"]["poses"]
            )
            wave, _ = sf.read(other / "wave16k" / f"{recording_id}.wav", dtype="float32")
            assert wave.shape != recording["wave"].shape or not np.array_equal(
                wave, recording["wave"]
            )


# ---------------------------------------------------------------------------------------- motion
def test_motion_is_plausible(recordings):
    for recording_id, recording in recordings.items():
        fields, q = recording["fields"], recording["positions"]
        assert np.isfinite(fields["poses"]).all() and np.isfinite(q).all(), recording_id
        lowest_foot = q[:, FOOT_JOINTS, 1].min(axis=1)
        assert abs(lowest_foot.mean()) < 0.05 and np.abs(lowest_foot).max() < 0.1
        assert (q[:, 15, 1] - q[:, 0, 1]).min() > 0.4  # head well above the pelvis
        for wrist, shoulder in ((LEFT_WRIST, LEFT_SHOULDER), (RIGHT_WRIST, RIGHT_SHOULDER)):
            assert (q[:, wrist, 1] < q[:, shoulder, 1]).mean() > 0.9
        # Hands and fingertips never inside the torso: horizontal distance to the spine axis.
        for joints in ([LEFT_WRIST, RIGHT_WRIST], list(SMPLX_FINGERTIPS)):
            offset = q[:, joints, None][..., [0, 2]] - q[:, None, TORSO_JOINTS][..., [0, 2]]
            assert np.linalg.norm(offset, axis=-1).min() > 0.12, recording_id
        speed = np.linalg.norm(np.diff(q, axis=0), axis=-1) * 30
        assert speed.max() < 4.0  # m/s: smooth, no frame-to-frame jumps
        # The root sways by millimetres to centimetres.
        assert np.ptp(fields["trans"][:, [0, 2]], axis=0).max() < 0.1
        poses = fields["poses"].reshape(-1, 55, 3)
        assert np.linalg.norm(poses, axis=-1).max() < np.pi
        # Elbows flex one way only (left about -y, right about +y); finger curl within 0..1.5 rad.
        assert (poses[:, 18, 1] <= 1e-6).all() and (poses[:, 19, 1] >= -1e-6).all()
        assert np.linalg.norm(poses[:, 25:], axis=-1).max() < 1.6
        jaw = poses[:, 22]
        assert (jaw[:, 0] >= -1e-6).all() and jaw[:, 0].max() < 0.41


def test_face_follows_the_audio_envelope(recordings):
    for recording_id, recording in recordings.items():
        fields = recording["fields"]
        loudness = _frame_rms(recording["wave"], fields["poses"].shape[0])
        jaw = fields["poses"][:, 66]
        # The face follows a compressed (monotone, non-linear) envelope: rank correlation.
        assert spearmanr(loudness, jaw).statistic > 0.8, recording_id
        face = fields["expressions"]
        for k in range(10):
            assert abs(spearmanr(loudness, face[:, k]).statistic) > 0.8, (recording_id, k)
        assert face[:, 10:].std() < 0.1


def test_gestures_follow_audio_onsets(recordings):
    librosa = import_librosa()

    ids = sorted(recordings)
    onsets, strong_onsets, beats, seconds = {}, {}, {}, {}
    for recording_id in ids:
        wave = recordings[recording_id]["wave"]
        found = librosa.onset.onset_detect(y=wave, sr=16000, hop_length=512, units="time")
        seconds[recording_id] = len(wave) / 16000
        assert 2.0 < len(found) / seconds[recording_id] < 10.0  # syllable-like onset rate
        onsets[recording_id] = found
        # Stressed syllables are louder: keep the loudest third of the onsets.
        starts = (found * 16000).astype(int)
        loudness = np.array([np.sqrt(np.mean(wave[s : s + 1600] ** 2)) for s in starts])
        strong_onsets[recording_id] = found[loudness >= np.quantile(loudness, 2 / 3)]
        beats[recording_id] = _motion_beats(recordings[recording_id]["positions"])

    rng = np.random.default_rng(0)
    for audio_onsets, sigma, margin in ((onsets, 0.3, 0.02), (strong_onsets, 0.1, 0.1)):
        truth, shifted, mismatched = [], [], []
        for index, recording_id in enumerate(ids):
            on, motion, length = (
                audio_onsets[recording_id],
                beats[recording_id],
                seconds[recording_id],
            )
            truth.append(_beat_align(on, motion, sigma))
            offsets = rng.uniform(2.0, length - 2.0, 10)
            shifted.append(
                np.mean([_beat_align(on, np.sort((motion + o) % length), sigma) for o in offsets])
            )
            other = audio_onsets[ids[(index + 1) % len(ids)]]
            mismatched.append(_beat_align(other[other < length], motion, sigma))
        assert np.mean(truth) > np.mean(shifted) + margin, (sigma, truth, shifted)
        assert np.mean(truth) > np.mean(mismatched) + margin, (sigma, truth, mismatched)


def test_speakers_differ_in_handedness(recordings):
    """Left versus right hand travel (relative to the chest) separates the speakers."""
    travel = defaultdict(lambda: np.zeros(2))
    for recording in recordings.values():
        q = recording["positions"]
        hands = q[:, [LEFT_WRIST, RIGHT_WRIST]] - q[:, None, SPINE3]
        travel[recording["speaker"]] += np.linalg.norm(np.diff(hands, axis=0), axis=-1).sum(0)
    log_ratio = {s: math.log(left / right) for s, (left, right) in travel.items()}
    assert max(log_ratio.values()) - min(log_ratio.values()) > math.log(2.0), log_ratio


def test_every_local_rotation_channel_varies(eval_corpus):
    """Every one of the 330 local 6D channels varies, as in motion capture: no joint is frozen.

    Measured over the datamodule's default corpus (generator version 2): the smallest
    per-channel standard deviation is 1.4e-3 (jaw, R00: its side motion), 22 channels are below
    3e-3; before the micro-motion (version 1), 132 channels were below 1e-3 and 104 exactly
    constant (hips, knees, ankles, feet, collars, elbows, wrists, jaw, fingers, thumbs).
    """
    floor = 1e-3
    rot6d = []
    for recording_id in _read_splits(eval_corpus):
        with np.load(eval_corpus / "smplxflame_30" / f"{recording_id}.npz") as data:
            rot6d.append(_local_rot6d(data["poses"]))
    std = np.concatenate(rot6d).std(axis=0)
    assert std.shape == (330,)
    frozen = [
        f"{SMPLX_JOINT_NAMES[c // 6]}[{c % 6}]={std[c]:.1e}" for c in np.flatnonzero(std < floor)
    ]
    assert not frozen, frozen


# ---------------------------------------------------------------------------------------- eval split
def test_eval_minutes_gives_large_val_and_test_and_keeps_train(eval_corpus):
    """With ``eval_minutes=4`` (the datamodule's default) val and test hold about 4 minutes each, two
    recordings of about 30 s per speaker, enough for an FGD over 16-frame rows (>= 300 each);
    train and additional keep exactly the recordings the plan without ``eval_minutes`` gives."""
    splits = _read_splits(eval_corpus)
    frames = {i: sf.info(eval_corpus / "wave16k" / f"{i}.wav").frames * 30 // 16000 for i in splits}
    for split in ("val", "test"):
        ids = [i for i, t in splits.items() if t == split]
        assert sorted(int(i.split("_")[0]) for i in ids) == [1, 1, 2, 2, 3, 3, 4, 4]
        assert all(27.0 <= frames[i] / 30 <= 33.0 for i in ids), [frames[i] / 30 for i in ids]
        seconds = sum(frames[i] for i in ids) / 30
        assert seconds == pytest.approx(EVAL_MINUTES * 60, rel=0.1) and seconds >= 160
        assert sum(frames[i] // 16 for i in ids) >= 300

    without = [r for r in synthetic._plan_corpus(4, 6.0, 0) if r.split in ("train", "additional")]
    # The same train recordings (ids, lengths and, below, content); the additional one keeps its
    # length (its take number follows the longer val and test parts).
    train = {i: frames[i] for i, t in splits.items() if t == "train"}
    assert train == {r.recording_id: r.num_frames for r in without if r.split == "train"}
    additional = [frames[i] for i, t in splits.items() if t == "additional"]
    assert additional == [r.num_frames for r in without if r.split == "additional"]
    first = next(r for r in without if r.split == "train")
    style = speaker_style(0, first.speaker)
    fields, wave = synthetic._synthesize_recording(0, first, style, speaker_rest_joints(style))
    with np.load(eval_corpus / "smplxflame_30" / f"{first.recording_id}.npz") as data:
        assert np.array_equal(data["poses"], fields["poses"])
    assert np.array_equal(
        sf.read(eval_corpus / "wave16k" / f"{first.recording_id}.wav", dtype="float32")[0], wave
    )


def test_minimum_eval_corpus(tmp_path):
    least = minimum_eval_minutes(3)
    root = write_synthetic_beat2(
        tmp_path / "least", speakers=3, minutes=minimum_minutes(3), eval_minutes=least,
        progress=False,
    )  # fmt: skip
    splits = _read_splits(root)
    assert len(splits) == 3 * 3 + 1
    for recording_id, split in splits.items():
        seconds = sf.info(root / "wave16k" / f"{recording_id}.wav").duration
        assert seconds >= synthetic.MIN_RECORDING_SECONDS - 1e-9, (recording_id, split)
    with pytest.raises(ValueError, match=f"eval_minutes >= {least:g}"):
        write_synthetic_beat2(tmp_path / "less", speakers=3, eval_minutes=least - 0.05)
    assert not (tmp_path / "less").exists()


# ---------------------------------------------------------------------------------------- writing
def test_existing_out_dir_and_overwrite(tmp_path):
    small = {"speakers": 1, "minutes": minimum_minutes(1), "progress": False}
    target = tmp_path / "corpus"
    target.mkdir()
    write_synthetic_beat2(target, **small)  # an existing empty folder is fine
    (target / "marker.txt").write_text("old")
    with pytest.raises(FileExistsError, match="overwrite=True"):
        write_synthetic_beat2(target, **small)
    assert (target / "marker.txt").read_text() == "old"
    write_synthetic_beat2(target, overwrite=True, seed=3, **small)
    assert not (target / "marker.txt").exists() and (target / "train_test_split.csv").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["corpus"]  # no staging or retired folders

    unrelated = tmp_path / "not_a_corpus"
    unrelated.mkdir()
    (unrelated / "notes.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="does not look like a BEAT2 corpus"):
        write_synthetic_beat2(unrelated, overwrite=True, **small)
    assert (unrelated / "notes.txt").read_text() == "keep me"
    a_file = tmp_path / "file"
    a_file.write_text("x")
    with pytest.raises(FileExistsError, match="not a folder"):
        write_synthetic_beat2(a_file, overwrite=True, **small)


def test_a_failure_leaves_no_partial_corpus(tmp_path, monkeypatch):
    calls = []
    real_writer = synthetic._write_float_wav

    def failing_writer(path, samples):
        calls.append(path)
        if len(calls) == 2:
            raise RuntimeError("disk full")
        real_writer(path, samples)

    monkeypatch.setattr(synthetic, "_write_float_wav", failing_writer)
    small = {"speakers": 1, "minutes": minimum_minutes(1), "progress": False}
    with pytest.raises(RuntimeError, match="disk full"):
        write_synthetic_beat2(tmp_path / "corpus", **small)
    assert list(tmp_path.iterdir()) == []

    monkeypatch.setattr(synthetic, "_write_float_wav", real_writer)
    old = write_synthetic_beat2(tmp_path / "corpus", **small)
    before = _file_bytes(old)
    calls.clear()
    monkeypatch.setattr(synthetic, "_write_float_wav", failing_writer)
    with pytest.raises(RuntimeError, match="disk full"):
        write_synthetic_beat2(tmp_path / "corpus", overwrite=True, seed=5, **small)
    assert _file_bytes(old) == before  # the old corpus is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["corpus"]


def test_default_corpus_is_fast_and_shows_progress(tmp_path, capsys):
    start = time.perf_counter()
    root = write_synthetic_beat2(tmp_path / "default")
    elapsed = time.perf_counter() - start
    assert elapsed < 10.0  # 6 minutes of corpus; about 3 s on a 2-core CPU
    assert "synthetic BEAT2" in capsys.readouterr().err
    with open(root / "train_test_split.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert {int(r["id"].split("_")[0]) for r in rows} == {1, 2, 3, 4}
    total = sum(sf.info(p).duration for p in (root / "wave16k").glob("*.wav"))
    assert total == pytest.approx(360.0, rel=0.1)


def test_minimum_corpus(tmp_path):
    least = minimum_minutes(3)
    root = write_synthetic_beat2(tmp_path / "least", speakers=3, minutes=least, progress=False)
    assert len(list((root / "smplxflame_30").glob("*.npz"))) == 3 * 3 + 1
    with pytest.raises(ValueError, match=f"minutes >= {least:g}"):
        write_synthetic_beat2(tmp_path / "less", speakers=3, minutes=least - 0.05)
    assert not (tmp_path / "less").exists()


@pytest.mark.parametrize(
    ("arguments", "error", "message"),
    [
        ({"speakers": 0}, ValueError, "between 1 and 30"),
        ({"speakers": 31}, ValueError, "between 1 and 30"),
        ({"speakers": 2.0}, TypeError, "integer"),
        ({"speakers": True}, TypeError, "integer"),
        ({"minutes": 0}, ValueError, "positive"),
        ({"minutes": -1.0}, ValueError, "positive"),
        ({"minutes": float("nan")}, ValueError, "positive"),
        ({"minutes": "2"}, TypeError, "number"),
        ({"minutes": 0.5}, ValueError, "too short for 4 speakers"),
        ({"seed": -1}, ValueError, "non-negative"),
        ({"seed": 1.5}, ValueError, "non-negative"),
        ({"eval_minutes": 0}, ValueError, "positive"),
        ({"eval_minutes": -4.0}, ValueError, "positive"),
        ({"eval_minutes": float("nan")}, ValueError, "positive"),
        ({"eval_minutes": float("inf")}, ValueError, "positive"),
        ({"eval_minutes": "4"}, TypeError, "number"),
        ({"eval_minutes": True}, TypeError, "number"),
        ({"eval_minutes": 0.3}, ValueError, "too short for 4 speakers"),
    ],
)
def test_argument_validation(tmp_path, arguments, error, message):
    with pytest.raises(error, match=message):
        write_synthetic_beat2(tmp_path / "corpus", progress=False, **arguments)
    assert list(tmp_path.iterdir()) == []
