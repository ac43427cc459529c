"""Skeleton videos, GIFs and the fingertip-trajectory figure, from Python and the command line."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import soundfile
import torch

from globaldiff.cli.analyze import main as analyze_main
from globaldiff.cli.render import main as render_main
from globaldiff.data import load_beat2_motion, save_beat2_motion
from globaldiff.kinematics import Skeleton, load_rest_joint_table
from globaldiff.representation import MotionRepresentation
from globaldiff.visualization import (
    RIGHT_MIDDLE_FINGERTIP,
    SkeletonRenderer,
    load_motion_positions,
    mean_acceleration,
    motion_positions,
    plot_fingertip_trajectories,
    render_video,
)

from ..test_generation import media_streams


def wobbling_motion(frames: int = 45, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None] / 30
    poses = 0.2 * np.sin(2 * np.pi * t + rng.uniform(0, 6, 165)) * rng.uniform(0, 1, 165)
    trans = np.c_[0.1 * np.sin(t), np.full_like(t, 1.0), np.zeros_like(t)]
    return poses.astype(np.float32), trans.astype(np.float32)


def test_positions_of_beat2_poses_match_the_representation(rest_joints_mat, beat2_npz):
    positions = load_motion_positions(beat2_npz, rest_joints_mat)
    motion = load_beat2_motion(beat2_npz)
    local = MotionRepresentation("local")
    frames = local.from_axis_angle(
        torch.from_numpy(motion.poses.reshape(len(motion.poses), -1)),
        torch.from_numpy(motion.trans),
    )
    skeleton = Skeleton.smplx(torch.from_numpy(load_rest_joint_table(rest_joints_mat)[2]))
    expected = MotionRepresentation("global").positions(
        MotionRepresentation("global").from_axis_angle(
            torch.from_numpy(motion.poses.reshape(len(motion.poses), -1)),
            torch.from_numpy(motion.trans),
        ),
        skeleton,
    )
    assert positions.shape == (1906, 55, 3)
    np.testing.assert_allclose(positions, expected.numpy(), atol=1e-4)
    np.testing.assert_allclose(positions, local.positions(frames, skeleton).numpy(), atol=1e-5)


def test_renderer_draws_each_panel_and_moves_with_the_motion():
    poses, trans = wobbling_motion()
    positions = motion_positions(poses, trans)
    renderer = SkeletonRenderer({"a": positions, "b": positions[::-1].copy()}, panel_size=160)
    width, height = renderer.size
    assert (width, height) == (320, 160)
    first, later = renderer.frame(0), renderer.frame(20)
    assert first.shape == (160, 320, 3) and first.dtype == np.uint8
    assert (first < 200).any(axis=-1)[:, :160].any() and (first < 200).any(axis=-1)[:, 160:].any()
    assert not np.array_equal(first, later)


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (np.zeros((10, 24, 3)), r"must be \(T, 55, 3\)"),
        (np.full((10, 55, 3), np.nan), "NaN"),
    ],
)
def test_renderer_rejects_bad_positions(bad, message):
    with pytest.raises(ValueError, match=message):
        SkeletonRenderer({"x": bad})


def test_side_by_side_video_with_speech_and_gif(tmp_path):
    import imageio.v3 as iio
    import imageio_ffmpeg

    poses, trans = wobbling_motion(60)
    positions = motion_positions(poses, trans)
    speech = tmp_path / "speech.wav"
    soundfile.write(speech, 0.1 * np.sin(np.arange(32_000) / 10), 16_000)
    written = render_video(
        tmp_path / "clip.mp4",
        {"ground truth": positions, "generated": positions + 0.01},
        audio_path=speech,
        gif_path=tmp_path / "clip.gif",
        panel_size=128,
        view="front",
    )
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(written["video"]))
    assert frames == 60 and seconds == pytest.approx(2.0, abs=0.05)
    assert media_streams(written["video"])[0] == ["Video", "Audio"]  # speech cut to the video
    assert iio.imread(written["gif"], index=None).shape == (30, 64, 128, 3)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.gif", "clip.mp4", "speech.wav"]


def test_video_without_audio_and_missing_audio(tmp_path):
    positions = motion_positions(*wobbling_motion(10))
    written = render_video(tmp_path / "silent.mp4", {"x": positions}, panel_size=64)
    assert media_streams(written["video"])[0] == ["Video"]
    with pytest.raises(FileNotFoundError, match="audio file not found"):
        render_video(tmp_path / "v.mp4", {"x": positions}, audio_path=tmp_path / "none.wav")
    assert not (tmp_path / "v.mp4").exists()


def test_mean_acceleration_of_a_parabola():
    t = np.arange(100) / 30
    trajectory = np.c_[0.5 * 2.0 * t**2, np.zeros_like(t), np.zeros_like(t)]  # a = 2 m/s^2
    assert mean_acceleration(trajectory) == pytest.approx(2.0)
    assert mean_acceleration(np.zeros((5, 3))) == 0.0


def test_fingertip_figure(tmp_path):
    smooth = motion_positions(*wobbling_motion(320))
    jittery = smooth + np.random.default_rng(0).normal(0, 0.004, smooth.shape).astype(np.float32)
    figure = plot_fingertip_trajectories({"global": smooth, "local": jittery}, tmp_path / "fig.png")
    assert (tmp_path / "fig.png").stat().st_size > 10_000
    labels = [t.get_text() for t in figure.axes[0].get_legend().get_texts()]
    assert labels[0].startswith("global (") and labels[1].startswith("local (")
    tip = smooth[:300, RIGHT_MIDDLE_FINGERTIP] - smooth[:300, 0]
    assert f"{mean_acceleration(tip):.2f}" in labels[0]
    with pytest.raises(ValueError, match="need more than"):
        plot_fingertip_trajectories({"x": smooth[:2]})


def test_render_and_trajectory_commands(tmp_path, capsys):
    poses, trans = wobbling_motion(40)
    a = save_beat2_motion(tmp_path / "2_a_0_1_1.npz", poses, trans)
    b = save_beat2_motion(tmp_path / "gen.npz", poses * 0.5, trans)
    speech = tmp_path / "s.wav"
    soundfile.write(speech, 0.1 * np.sin(np.arange(48_000) / 10), 16_000)
    code = render_main(
        [str(a), str(b), "--labels", "truth", "generated", "--audio", str(speech),
         "--out", str(tmp_path / "v.mp4"), "--start", "10", "--frames", "20", "--panel-size", "96"]
    )  # fmt: skip
    assert code == 0
    frames, seconds = __import__("imageio_ffmpeg").count_frames_and_secs(str(tmp_path / "v.mp4"))
    assert frames == 20 and seconds == pytest.approx(20 / 30, abs=0.05)
    assert render_main([str(tmp_path / "nope.npz"), "--out", str(tmp_path / "x.mp4")]) == 2
    assert "BEAT2 motion file not found" in capsys.readouterr().out
    assert render_main([str(a)]) == 2
    code = analyze_main(
        ["fingertip-trajectory", "--motion", f"local={a}", "--motion", f"global={b}",
         "--out", str(tmp_path / "tip.png"), "--frames", "30"]
    )  # fmt: skip
    assert code == 0 and (tmp_path / "tip.png").is_file()
    printed = capsys.readouterr().out
    assert "mean acceleration" in printed
    assert analyze_main(["fingertip-trajectory", "--motion", str(a), "--out", "x.png"]) == 2
    # The accelerations alone, as a table: the figures the console prints; b moves half as far.
    table = tmp_path / "tip.csv"
    command = ["fingertip-trajectory", "--motion", f"local={a}", "--motion", f"global={b}"]
    assert analyze_main([*command, "--csv", str(table), "--frames", "30"]) == 0
    rows = list(csv.DictReader(table.open()))
    assert [row["label"] for row in rows] == ["local", "global"]
    local, half = (float(row["mean_acceleration_m_s2"]) for row in rows)
    assert 0 < half < local and f"local: mean acceleration {local:.2f}" in printed
    assert analyze_main(command) == 2
    assert "give --out FIGURE, --csv TABLE, or both" in capsys.readouterr().out


def test_the_3d_view_shows_depth_motion_that_the_front_view_cannot():
    """A wrist and its fingers moving straight towards the camera: the same picture in the flat
    front view, another in the perspective view (front-left and side cameras)."""
    from globaldiff.visualization import PerspectiveRenderer

    rest = Skeleton.smplx().rest_joints.numpy()
    still = np.repeat(rest[None], 2, axis=0)
    moved = still.copy()
    moved[1, [21, *range(40, 55)], 2] += 0.3  # the right hand, 30 cm towards +z (the front)
    front = SkeletonRenderer({"x": moved}, panel_size=160)
    assert np.array_equal(front.frame(0)[:-24], front.frame(1)[:-24])  # (the clock below)
    renderer = PerspectiveRenderer({"ground truth": still, "generated": moved})
    assert renderer.size == (1280, 720)
    first, second = renderer.frame(0), renderer.frame(1)
    assert first.shape == (720, 1280, 3)
    changed = np.abs(first.astype(int) - second.astype(int)).sum(-1) > 0
    changed[-24:] = False  # the clock
    assert not changed[:, :640].any()  # the still panel stays
    assert changed[:, 640:].sum() > 200  # the moving hand shows in both of its cameras
    assert changed[:, 640:1024].any() and changed[:, 1024:].any()


def test_render_video_writes_the_3d_view_by_default(tmp_path):
    import imageio.v3 as iio

    poses, trans = wobbling_motion(frames=20)
    positions = motion_positions(poses, trans)
    written = render_video(tmp_path / "clip.mp4", {"a": positions, "b": positions})
    assert iio.imread(written["video"], index=0).shape == (720, 1280, 3)
    written = render_video(tmp_path / "small.mp4", {"a": positions}, size=(640, 360))
    assert iio.imread(written["video"], index=0).shape == (368, 640, 3)  # H.264: multiples of 16
    with pytest.raises(ValueError, match="view must be one of"):
        render_video(tmp_path / "x.mp4", {"a": positions}, view="top")
