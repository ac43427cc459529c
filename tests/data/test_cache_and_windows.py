"""The preprocessed cache (reuse, invalidation, atomicity, train-only stats) and the windows."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from globaldiff.data import MotionWindows, build_cache, select_recordings, window_starts
from globaldiff.data.audio import LibrosaFeatures
from globaldiff.kinematics import SMPLX_MIRROR_JOINTS, Skeleton, mirror_points
from globaldiff.representation import MotionRepresentation

from .conftest import write_recording

NEUTRAL = Skeleton.smplx().rest_joints.numpy()


def _build(root, cache_dir, kind="global", **kwargs):
    return build_cache(
        cache_dir,
        select_recordings(root),
        MotionRepresentation(kind),
        LibrosaFeatures(),
        NEUTRAL,
        progress=False,
        **kwargs,
    )


def test_cache_is_built_once_and_reused(tiny_corpus, tmp_path, monkeypatch):
    cache = _build(tiny_corpus, tmp_path / "cache")
    assert cache.splits == ("train", "val", "test")
    train = cache.split("train")
    assert train.num_frames == 150 + 120 + 130 and train.motion.shape == (400, 333)
    assert isinstance(train.motion, np.memmap) and not train.motion.flags.writeable
    assert train.audio.shape == (400, 67) and train.rest_joints.shape == (3, 55, 3)
    assert [r.id for r in train.recordings] == ["1_alice_0_1_1", "1_alice_0_2_2", "2_bruno_0_1_1"]
    import globaldiff.data.cache as cache_module

    monkeypatch.setattr(
        cache_module, "load_recording", lambda *a, **k: pytest.fail("reloaded a recording")
    )
    again = _build(tiny_corpus, tmp_path / "cache")
    assert again.path == cache.path


def test_cache_rebuilds_when_files_or_config_change(tiny_corpus, tmp_path):
    first = _build(tiny_corpus, tmp_path / "cache")
    assert _build(tiny_corpus, tmp_path / "cache", kind="local").path != first.path
    assert _build(tiny_corpus, tmp_path / "cache", duration_tolerance_s=0.5).path != first.path
    write_recording(tiny_corpus, "1_alice_0_1_1", 150, seed=99)  # same name, new content
    changed = _build(tiny_corpus, tmp_path / "cache")
    assert changed.path != first.path
    assert not np.array_equal(
        changed.split("train").motion[:150], first.split("train").motion[:150]
    )


def test_stats_come_from_the_training_split_only(tiny_corpus, tmp_path):
    cache = _build(tiny_corpus, tmp_path / "cache")
    train = np.asarray(cache.split("train").motion, dtype=np.float64)
    np.testing.assert_allclose(cache.stats["motion_mean"], train.mean(0), atol=1e-5)
    np.testing.assert_allclose(
        cache.stats["motion_std"], np.maximum(train.std(0), 1e-4), rtol=1e-3, atol=1e-5
    )
    assert cache.stats["audio_std"].shape == (67,) and cache.stats["expressions_mean"].shape == (
        100,
    )
    assert (cache.path / "stats.npz").is_file()


def test_interrupted_build_leaves_no_partial_cache(tiny_corpus, tmp_path, monkeypatch):
    import globaldiff.data.cache as cache_module

    real = cache_module.load_recording
    calls = {"n": 0}

    def crash_on_third(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(cache_module, "load_recording", crash_on_third)
    with pytest.raises(KeyboardInterrupt):
        _build(tiny_corpus, tmp_path / "cache")
    assert list((tmp_path / "cache").iterdir()) == []
    monkeypatch.setattr(cache_module, "load_recording", real)
    assert _build(tiny_corpus, tmp_path / "cache").split("train").num_frames == 400


def test_missing_speaker_rest_joints_is_an_error(tiny_corpus, tmp_path):
    with pytest.raises(KeyError, match="no rest joints for speaker 2"):
        build_cache(
            tmp_path,
            select_recordings(tiny_corpus),
            MotionRepresentation(),
            LibrosaFeatures(),
            {1: NEUTRAL},
            rest_joint_source="table.npz",
            progress=False,
        )


def test_window_counts_and_fields(tiny_corpus, tmp_path):
    assert window_starts([150, 59, 60, 80], window=60, stride=20).tolist() == [
        [0, 0],
        [0, 20],
        [0, 40],
        [0, 60],
        [0, 80],
        [2, 0],
        [3, 0],
        [3, 20],
    ]
    cache = _build(tiny_corpus, tmp_path / "cache")
    split = cache.split("train")
    windows = MotionWindows(split, MotionRepresentation(), window=60, stride=20, seed_frames=8)
    assert len(windows) == 5 + 4 + 4  # recordings of 150, 120 and 130 frames
    item = windows[6]
    assert item["motion"].shape == (60, 333) and item["seed"].shape == (8, 333)
    torch.testing.assert_close(item["seed"], item["motion"][:8])
    assert item["audio"].shape == (60, 67) and item["expressions"].shape == (60, 100)
    assert item["speaker"].item() == 1 and item["index"].item() == 6
    recording, offset = windows.starts[6]
    start = split.recordings[recording].start + offset
    np.testing.assert_array_equal(item["motion"].numpy(), split.motion[start : start + 60])
    np.testing.assert_array_equal(
        item["audio"].numpy(), split.audio[start : start + 60]
    )  # same frames


def test_audio_and_motion_stay_aligned_frame_by_frame(tmp_path):
    """A recording whose audio bursts exactly when the hand moves: both land on the same frame."""
    import soundfile

    from .conftest import write_split

    root = tmp_path / "corpus"
    frames, sr = 180, 16000
    poses = np.zeros((frames, 165), np.float32)
    audio = np.zeros(frames * sr // 30, np.float32)
    events = [30, 75, 140]
    for f in events:
        poses[f:, 3 * 21 + 2] += 0.5  # right wrist turns at frame f
        burst = np.arange(1600)
        audio[f * sr // 30 : f * sr // 30 + 1600] = (
            0.5 * np.sin(2 * np.pi * 300 * burst / sr) * np.exp(-burst / 500)
        )
    write_recording(root, "1_a_0_1_1", frames, seed=0, poses=poses)
    soundfile.write(root / "wave16k" / "1_a_0_1_1.wav", audio, sr, subtype="FLOAT")
    write_split(root, [("1_a_0_1_1", "train")])
    cache = _build(root, tmp_path / "cache")
    split = cache.split("train")
    motion_change = np.abs(np.diff(np.asarray(split.motion), axis=0)).sum(1)
    motion_events = sorted(np.argsort(motion_change)[-3:] + 1)
    audio_events = sorted(np.argsort(split.audio[:, 64])[-3:])
    assert motion_events == events
    assert all(abs(a - m) <= 1 for a, m in zip(audio_events, motion_events, strict=True))


def test_mirror_augmentation_never_mutates_the_cache(tiny_corpus, tmp_path):
    cache = _build(tiny_corpus, tmp_path / "cache")
    split = cache.split("train")
    before = np.array(split.motion)
    plain = MotionWindows(split, MotionRepresentation(), mirror_prob=0.0)
    always = MotionWindows(split, MotionRepresentation(), mirror_prob=1.0)
    item, flipped = plain[3], always[3]
    assert not item["mirrored"] and flipped["mirrored"]
    torch.testing.assert_close(flipped["motion"], MotionRepresentation().mirror(item["motion"]))
    torch.testing.assert_close(
        flipped["rest_joints"], mirror_points(item["rest_joints"][list(SMPLX_MIRROR_JOINTS)])
    )
    np.testing.assert_array_equal(np.array(split.motion), before)
    with pytest.raises(ValueError, match="seed_frames"):
        MotionWindows(split, MotionRepresentation(), window=8, seed_frames=8)


def test_cache_carries_each_recordings_betas(tmp_path):
    """``{split}/betas.npy`` holds each recording's npz betas (zero-padded or cut to 300)."""
    from .conftest import write_split

    root = tmp_path / "corpus"
    rng = np.random.default_rng(7)
    betas = {
        "1_a_0_1_1": rng.normal(0, 1, 300).astype(np.float32),
        "1_a_0_2_2": rng.normal(0, 1, 10).astype(np.float32),  # short: zero-padded
        "2_b_0_1_1": rng.normal(0, 1, 400).astype(np.float32),  # long: the first 300
        "2_b_0_2_2": rng.normal(0, 1, 300).astype(np.float32),
    }
    splits = {"1_a_0_1_1": "train", "1_a_0_2_2": "train", "2_b_0_1_1": "train"}
    for k, (recording_id, values) in enumerate(betas.items()):
        write_recording(root, recording_id, 70 + 10 * k, seed=k, betas=values)
    write_split(root, [(i, splits.get(i, "test")) for i in betas])
    cache = _build(root, tmp_path / "cache")
    for name in cache.splits:
        split = cache.split(name)
        assert split.betas.shape == (len(split.recordings), 300)
        assert split.betas.dtype == np.float32
        assert (cache.path / name / "betas.npy").is_file()
        for index, info in enumerate(split.recordings):
            with np.load(root / "smplxflame_30" / f"{info.id}.npz") as npz:
                expected = np.zeros(300, np.float32)
                stored = npz["betas"][:300]
                expected[: len(stored)] = stored
            got = split.recording(index)["betas"]
            assert isinstance(got, torch.Tensor) and got.dtype == torch.float32
            assert got.shape == (300,)
            np.testing.assert_array_equal(got.numpy(), expected)
    np.testing.assert_array_equal(cache.split("train").betas[1, 10:], 0.0)
    np.testing.assert_array_equal(cache.split("train").betas[2], betas["2_b_0_1_1"][:300])


def test_a_cache_of_an_older_format_is_rebuilt_not_read(tiny_corpus, tmp_path, monkeypatch):
    import globaldiff.data.cache as cache_module

    # What the code before betas.npy wrote: the same config under version 1, without betas.
    monkeypatch.setattr(cache_module, "CACHE_VERSION", 1)
    old = _build(tiny_corpus, tmp_path / "cache")
    for name in old.splits:
        (old.path / name / "betas.npy").unlink()
    monkeypatch.undo()
    assert cache_module.CACHE_VERSION >= 2

    loads = {"n": 0}
    real = cache_module.load_recording

    def counting(*args, **kwargs):
        loads["n"] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(cache_module, "load_recording", counting)
    new = _build(tiny_corpus, tmp_path / "cache")
    assert new.path != old.path  # rebuilt from every recording
    assert loads["n"] == len(select_recordings(tiny_corpus)) == 5
    assert new.meta["config"]["version"] == cache_module.CACHE_VERSION
    assert new.split("train").recording(0)["betas"].shape == (300,)
    assert (old.path / "meta.json").is_file()  # left alone, and never opened as current
    with pytest.raises(ValueError, match="format version 1.*preprocess again"):
        cache_module.MotionCache(old.path)
