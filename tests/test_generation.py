"""Speech file -> BEAT2 npz + video: formats, rates, frame counts, streams, and every bad input."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile

from globaldiff.data import load_audio, load_beat2_motion
from globaldiff.generation import SpeechToMotion, find_audio_files

from .configs import compose_config


def speech_like(seconds: float, rate: int, channels: int = 1, seed: int = 0) -> np.ndarray:
    """Voiced syllables (a pitched tone under a 4 Hz envelope) with a little noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(seconds * rate)) / rate
    envelope = np.clip(np.sin(2 * np.pi * 4 * t), 0, None) ** 2
    wave = 0.3 * envelope * np.sin(2 * np.pi * 160 * t) + 0.01 * rng.standard_normal(len(t))
    return np.repeat(wave[:, None], channels, axis=1) if channels > 1 else wave


def write_speech(path: Path, seconds: float, rate: int = 16_000, channels: int = 1) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    soundfile.write(path, speech_like(seconds, rate, channels), rate)
    return path


def media_streams(path: Path) -> tuple[list[str], float]:
    """The stream kinds (``"Video"``, ``"Audio"``) and the duration in seconds ffmpeg reports."""
    import imageio_ffmpeg

    info = subprocess.run(
        [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)],
        capture_output=True,
        text=True,
    ).stderr
    kinds = re.findall(r"Stream #\d+:\d+.*?: (Video|Audio):", info)
    h, m, s = re.search(r"Duration: (\d+):(\d+):([\d.]+)", info).groups()
    return kinds, 3600 * int(h) + 60 * int(m) + float(s)


@pytest.fixture(scope="module")
def generator(generator_ckpt) -> SpeechToMotion:
    return SpeechToMotion.from_checkpoint(generator_ckpt)


def test_checkpoint_records_encoder_and_speakers(generator):
    assert generator.speakers == [1, 2, 3, 4]
    assert generator.module.hparams.audio_config["_target_"].endswith("LibrosaFeatures")
    assert generator.fps == 30


@pytest.mark.parametrize(
    ("name", "seconds", "rate", "channels"),
    [
        ("one_second.wav", 1.0, 16_000, 1),
        ("stereo_44k.flac", 2.5, 44_100, 2),
        ("odd_22k.ogg", 4.37, 22_050, 1),
        ("speech_48k.mp3", 3.2, 48_000, 2),
    ],
)
def test_npz_round_trips_through_the_beat2_reader(
    generator, tmp_path, name, seconds, rate, channels
):
    audio = write_speech(tmp_path / name, seconds, rate, channels)
    decoded = len(load_audio(audio)) / 16_000  # mp3 pads a few ms; the decoded length counts
    paths = generator.generate_file(audio, speaker=2, out_dir=tmp_path / "out", render=False)
    assert set(paths) == {"npz"} and paths["npz"] == tmp_path / "out" / f"{audio.stem}.npz"
    motion = load_beat2_motion(paths["npz"])
    expected = round(decoded * 30)
    assert motion.num_frames == expected
    if not name.endswith(".mp3"):
        assert expected == round(seconds * 30)
    assert motion.poses.shape == (expected, 55, 3)
    assert motion.expressions.shape == (expected, 100)
    assert motion.betas.shape == (300,) and motion.fps == 30
    assert motion.model == "smplx2020" and motion.gender == "neutral"
    with np.load(paths["npz"]) as raw:  # BEAT2's own keys and dtypes
        assert set(raw.files) == {
            "betas", "poses", "expressions", "trans", "model", "gender", "mocap_frame_rate",
        }  # fmt: skip
        assert raw["poses"].shape == (expected, 165) and raw["poses"].dtype == np.float32
        assert raw["mocap_frame_rate"].dtype == np.int32
    assert not list((tmp_path / "out").glob(".*"))  # no temporary files left


def test_generation_is_deterministic_and_seed_dependent(generator, tmp_path):
    audio = write_speech(tmp_path / "a.wav", 2.0)
    first, again = generator(audio, 1, seed=3), generator(audio, 1, seed=3)
    other = generator(audio, 1, seed=4)
    np.testing.assert_array_equal(first.poses, again.poses)
    assert not np.allclose(first.poses, other.poses)


def test_video_has_picture_and_speech_of_the_right_length(generator, tmp_path):
    audio = write_speech(tmp_path / "talk.wav", 2.0, rate=24_000, channels=2)
    paths = generator.generate_file(audio, speaker=3, out_dir=tmp_path / "out", gif=True)
    assert set(paths) == {"npz", "video", "gif"}
    kinds, duration = media_streams(paths["video"])
    assert kinds == ["Video", "Audio"]
    assert duration == pytest.approx(2.0, abs=0.1)
    import imageio.v3 as iio

    gif = iio.imread(paths["gif"], index=None)
    assert gif.shape[0] == 30  # every 2nd of the 60 frames


def test_seed_npz_seeds_the_first_frames_and_gives_betas(generator, tmp_path, beat2_npz):
    audio = write_speech(tmp_path / "s.wav", 1.5)
    result = generator(audio, 2, seed_npz=beat2_npz)
    truth = load_beat2_motion(beat2_npz)
    np.testing.assert_allclose(result.betas, truth.betas)
    module, flow = generator.module, generator.module.flow
    try:
        # Official joins keep the first window's frames, which the sampler pulls towards the seed
        # (seed_blend); at full blending they are the seed itself, and the filter leaves them.
        flow.seed_blend = 1.0
        exact = generator(audio, 2, seed_npz=beat2_npz)
        np.testing.assert_allclose(exact.poses[:8], truth.poses[:8].reshape(8, -1), atol=2e-3)
        np.testing.assert_allclose(exact.trans[:8], truth.trans[:8], atol=1e-5)
        # Cross-faded joins without blending: 8/9 seed at frame 0, not the mean pose.
        flow.seed_blend, module.hparams.join = 0.0, "crossfade"
        faded, unseeded = generator(audio, 2, seed_npz=beat2_npz), generator(audio, 2)
        seeded_error = np.linalg.norm(faded.poses[0] - truth.poses[0].reshape(-1))
        assert seeded_error < 0.5 * np.linalg.norm(unseeded.poses[0] - truth.poses[0].reshape(-1))
    finally:
        flow.seed_blend, module.hparams.join = 0.5, "average"


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: write_speech(p / "short.wav", 0.5), r"0\.50 s long; give at least 1 s"),
        (lambda p: (soundfile.write(p / "quiet.wav", np.zeros(32_000), 16_000), p / "quiet.wav")[1],
         "is silent"),
        (lambda p: ((p / "junk.wav").write_bytes(b"not audio at all" * 64), p / "junk.wav")[1],
         "cannot read audio file .*junk.wav"),
        (lambda p: p / "missing.wav", "audio file not found: .*missing.wav"),
    ],
)  # fmt: skip
def test_bad_audio_is_a_clear_error_with_no_output(generator, tmp_path, make, message):
    audio = make(tmp_path)
    with pytest.raises((ValueError, FileNotFoundError), match=message):
        generator.generate_file(audio, speaker=1, out_dir=tmp_path / "out")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_unknown_speaker_names_the_known_ones(generator, tmp_path):
    audio = write_speech(tmp_path / "a.wav", 1.0)
    with pytest.raises(ValueError, match=r"unknown speaker 9: .*speakers \[1, 2, 3, 4\]"):
        generator.generate_file(audio, speaker=9, out_dir=tmp_path / "out")


def test_failed_render_leaves_no_npz(generator, tmp_path, monkeypatch):
    import globaldiff.visualization as visualization

    def broken(*args, **kwargs):
        raise RuntimeError("encoder crashed")

    monkeypatch.setattr(visualization, "render_video", broken)
    audio = write_speech(tmp_path / "a.wav", 1.0)
    with pytest.raises(RuntimeError, match="encoder crashed"):
        generator.generate_file(audio, speaker=1, out_dir=tmp_path / "out")
    assert not any((tmp_path / "out").iterdir())


def test_batch_mode_checks_every_file_first(generator, tmp_path):
    folder = tmp_path / "speech"
    write_speech(folder / "a.wav", 1.2)
    write_speech(folder / "b.flac", 1.0, rate=8_000)
    write_speech(folder / "c.wav", 0.3)
    (folder / "notes.txt").write_text("not audio")
    files = find_audio_files(folder)
    assert [f.name for f in files] == ["a.wav", "b.flac", "c.wav"]
    with pytest.raises(ValueError, match="c.wav is 0.30 s long"):
        generator.generate_files(files, 1, tmp_path / "out", render=False)
    assert not (tmp_path / "out").exists()
    outputs, skipped = generator.generate_files(
        files, 1, tmp_path / "out", skip_bad_files=True, render=False
    )
    assert [o["npz"].name for o in outputs] == ["a.npz", "b.npz"]
    assert [s[0].name for s in skipped] == ["c.wav"]
    assert load_beat2_motion(tmp_path / "out" / "b.npz").num_frames == 30


def test_empty_folder_and_checkpoint_errors(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no audio files in"):
        find_audio_files(tmp_path / "empty")
    with pytest.raises(FileNotFoundError, match="generator checkpoint not found"):
        SpeechToMotion.from_checkpoint(tmp_path / "nope.ckpt")
    (tmp_path / "bad.ckpt").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="cannot load .*bad.ckpt as a GlobalDiff generator"):
        SpeechToMotion.from_checkpoint(tmp_path / "bad.ckpt")


def test_checkpoint_without_encoder_record_asks_for_one(generator):
    module = generator.module
    saved = module.hparams.audio_config
    module.hparams.audio_config = None
    try:
        with pytest.raises(ValueError, match="does not record its audio encoder"):
            SpeechToMotion(module)
        from globaldiff.data import LibrosaFeatures

        assert SpeechToMotion(module, audio_encoder=LibrosaFeatures()).fps == 30
    finally:
        module.hparams.audio_config = saved


def test_generate_config_and_function(generator_ckpt, tmp_path):
    from globaldiff.cli.generate import _speech_override, generate

    assert _speech_override("audio=a b.wav") == "speech_path=a b.wav"
    assert _speech_override("speaker=2") == "speaker=2"
    write_speech(tmp_path / "in" / "x.wav", 1.0)
    cfg = compose_config(
        tmp_path,
        [f"ckpt_path={generator_ckpt}", f"speech_path={tmp_path / 'in'}", "speaker=4",
         f"out_dir={tmp_path / 'out'}", "render=false", "progress=false"],
        config_name="generate",
    )  # fmt: skip
    result = generate(cfg)
    assert result["outputs"][0]["npz"] == tmp_path / "out" / "x.npz"


def test_command_line(generator_ckpt, tmp_path):
    audio = write_speech(tmp_path / "speech.wav", 1.0)
    command = [
        sys.executable, "-m", "globaldiff.cli.generate", f"ckpt_path={generator_ckpt}",
        f"audio={audio}", "speaker=2", f"out_dir={tmp_path / 'out'}", "progress=false",
        f"hydra.run.dir={tmp_path / 'run'}",
    ]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["speech.mp4", "speech.npz"]
    bad = subprocess.run(
        [*command[:5], "speaker=17", *command[6:]], capture_output=True, text=True, timeout=300
    )
    assert bad.returncode == 2
    assert "unknown speaker 17" in bad.stderr + bad.stdout


def test_a_checkpoint_of_the_official_script_writes_motion(tmp_path, monkeypatch):
    """``globaldiff-generate ckpt_path=<epoch_N of the official script>``: the network at its
    size, the face model found beside it; the audio encoder given (the checkpoint records none)."""
    from globaldiff.cli.generate import generate
    from globaldiff.data.beat2 import load_beat2_motion

    from .official_files import write_official_checkpoint, write_official_clone

    monkeypatch.delenv("GLOBALDIFF_WAVLM_DIR", raising=False)
    path = write_official_checkpoint(write_official_clone(tmp_path / "GlobalDiff", face={}))
    write_speech(tmp_path / "in" / "x.wav", 2.5)
    common = [f"ckpt_path={path}", f"speech_path={tmp_path / 'in'}", "speaker=2",
              f"out_dir={tmp_path / 'out'}", "render=false", "progress=false"]  # fmt: skip
    with pytest.raises(ValueError, match=r"epoch_19 is a checkpoint of the official script, which "
                       r"records no audio encoder; it was trained on 67-d features"):  # fmt: skip
        generate(compose_config(tmp_path, common, config_name="generate"))
    cfg = compose_config(
        tmp_path, [*common, "audio_encoder={_target_: globaldiff.data.audio.LibrosaFeatures}"],
        config_name="generate",
    )  # fmt: skip
    written = generate(cfg)["outputs"][0]["npz"]
    motion = load_beat2_motion(written, expected_fps=30)
    assert motion.num_frames == 75 and np.isfinite(motion.poses).all()


def test_generation_writes_bvh_and_glb_beside_or_instead_of_the_npz(generator_ckpt, tmp_path):
    """``format=[npz,bvh,glb]``: the BVH holds the npz's frames on the speaker's body (its joints
    are the project's FK of the npz: tests/test_export.py)."""
    from globaldiff.cli.generate import generate

    write_speech(tmp_path / "in" / "x.wav", 1.5)
    common = [f"ckpt_path={generator_ckpt}", f"speech_path={tmp_path / 'in'}", "speaker=2",
              "render=false", "progress=false"]  # fmt: skip
    both = compose_config(
        tmp_path, [*common, f"out_dir={tmp_path / 'both'}", "format=[npz,bvh,glb]"],
        config_name="generate",
    )  # fmt: skip
    paths = generate(both)["outputs"][0]
    assert set(paths) == {"npz", "bvh", "glb"}
    frames = len(np.load(paths["npz"])["poses"])
    assert f"Frames: {frames}\n" in paths["bvh"].read_text()
    assert paths["glb"].read_bytes()[:4] == b"glTF"
    only = compose_config(
        tmp_path, [*common, f"out_dir={tmp_path / 'only'}", "format=bvh"], config_name="generate"
    )
    assert set(generate(only)["outputs"][0]) == {"bvh"}
    assert sorted(p.name for p in (tmp_path / "only").iterdir()) == ["x.bvh"]
