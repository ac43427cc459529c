"""Skeleton videos of SMPL-X motion: any BEAT2 npz, or several side by side (ground truth | generated).

Joint positions come from :mod:`globaldiff.kinematics` (the one home of the body maths); drawing is
matplotlib (Agg, one figure reused for every frame, only the line data changes); encoding is
imageio-ffmpeg (H.264 in MP4, the speech muxed in as AAC), and GIFs go through imageio's pillow
plugin. Every output is written to a temporary file and renamed, so a video is whole or absent.

    from globaldiff.visualization import render_video, motion_positions
    render_video("clip.mp4", {"ground truth": gt, "generated": gen}, audio_path="speech.wav")
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from ..kinematics import SMPLX_JOINT_GROUPS, SMPLX_PARENTS, Skeleton, load_rest_joint_table
from ..representation import MotionRepresentation
from ..utils.io import atomic_output

__all__ = [
    "SkeletonRenderer",
    "load_motion_positions",
    "motion_positions",
    "render_video",
    "write_gif",
    "write_speech_segment",
    "write_video",
]

# Bone colours by the part of the body the child joint belongs to.
_COLOURS = {"body": "#3b5b92", "left_hand": "#d1495b", "right_hand": "#2e933c", "face": "#edae49"}


def _bone_colours() -> list[str]:
    colours = []
    for child in range(1, len(SMPLX_PARENTS)):
        if child in SMPLX_JOINT_GROUPS["left_hand"]:
            colours.append(_COLOURS["left_hand"])
        elif child in SMPLX_JOINT_GROUPS["right_hand"]:
            colours.append(_COLOURS["right_hand"])
        elif child in SMPLX_JOINT_GROUPS["face"]:
            colours.append(_COLOURS["face"])
        else:
            colours.append(_COLOURS["body"])
    return colours


def motion_positions(
    poses: np.ndarray | torch.Tensor,
    trans: np.ndarray | torch.Tensor,
    rest_joints: np.ndarray | torch.Tensor | None = None,
) -> np.ndarray:
    """BEAT2 ``poses`` ``(T, 165)`` (local axis-angle) and ``trans`` ``(T, 3)`` -> joint positions
    ``(T, 55, 3)`` in metres, y up. ``rest_joints`` ``(55, 3)``: the speaker's body (default: the
    built-in neutral body)."""
    poses_t = torch.as_tensor(np.asarray(poses, dtype=np.float32)).reshape(len(poses), -1)
    trans_t = torch.as_tensor(np.asarray(trans, dtype=np.float32))
    skeleton = Skeleton.smplx(None if rest_joints is None else torch.as_tensor(rest_joints).float())
    local = MotionRepresentation("local")
    with torch.no_grad():
        return local.positions(local.from_axis_angle(poses_t, trans_t), skeleton).numpy()


def load_motion_positions(
    path: str | Path,
    rest_joints: str | Path | np.ndarray | None = None,
    speaker: int | None = None,
) -> np.ndarray:
    """Joint positions ``(T, 55, 3)`` of a BEAT2 npz. ``rest_joints``: a ``(55, 3)`` array, or a
    per-speaker file (``.mat``/``.npz``, the speaker from ``speaker`` or the file's BEAT2 id), or
    ``None`` for the neutral body."""
    from ..data.beat2 import load_beat2_motion, speaker_from_id

    motion = load_beat2_motion(path, expected_fps=None)
    rest = rest_joints
    if isinstance(rest_joints, str | Path):
        table = load_rest_joint_table(rest_joints)
        who = speaker if speaker is not None else speaker_from_id(Path(path).stem)
        if who not in table:
            raise KeyError(
                f"no rest joints for speaker {who} in {rest_joints}; it has {sorted(table)}"
            )
        rest = table[who]
    return motion_positions(motion.poses, motion.trans, rest)


class SkeletonRenderer:
    """Draw one or more position sequences ``(T, 55, 3)`` side by side, front view (x right, y up).

    Each panel keeps fixed axis limits over the whole clip (so translation shows) and the same
    scale as the others. ``panel_size`` is in pixels; the frame is ``(H, W, 3)`` uint8 with
    ``H = panel_size`` and ``W = panel_size * panels`` (rounded up to multiples of 16 for H.264).
    """

    def __init__(
        self,
        motions: Mapping[str, np.ndarray],
        fps: float = 30.0,
        panel_size: int = 384,
        dpi: int = 96,
    ) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure

        if not motions:
            raise ValueError("nothing to render: give at least one motion")
        self.titles = list(motions)
        self.motions = [np.asarray(m, dtype=np.float32) for m in motions.values()]
        for title, motion in zip(self.titles, self.motions, strict=True):
            if motion.ndim != 3 or motion.shape[1:] != (len(SMPLX_PARENTS), 3):
                raise ValueError(f"{title!r}: positions must be (T, 55, 3), got {motion.shape}")
            if not np.isfinite(motion).all():
                raise ValueError(f"{title!r}: positions contain NaN or infinite values")
        self.num_frames = min(len(m) for m in self.motions)
        self.fps = fps
        width = -(-panel_size * len(self.motions) // 16) * 16
        height = -(-panel_size // 16) * 16
        self.figure = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        FigureCanvasAgg(self.figure)  # off-screen, whatever backend pyplot uses
        self.figure.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.92, wspace=0.02)
        half = max(self._half_extent(m) for m in self.motions)
        colours = _bone_colours()
        self._bones = np.array([(SMPLX_PARENTS[c], c) for c in range(1, len(SMPLX_PARENTS))])
        self._lines: list[LineCollection] = []
        for k, (title, motion) in enumerate(zip(self.titles, self.motions, strict=True)):
            axes = self.figure.add_subplot(1, len(self.motions), k + 1)
            centre = 0.5 * (motion[..., :2].min(axis=(0, 1)) + motion[..., :2].max(axis=(0, 1)))
            axes.set_xlim(centre[0] - half, centre[0] + half)
            axes.set_ylim(centre[1] - half, centre[1] + half)
            axes.set_aspect("equal")
            axes.set_axis_off()
            axes.set_title(title, fontsize=11)
            lines = LineCollection(
                [], colors=colours, linewidths=2.0, capstyle="round", animated=True
            )
            axes.add_collection(lines)
            self._lines.append(lines)
        self._clock = self.figure.text(0.01, 0.01, "", fontsize=9, color="0.4", animated=True)
        # Blitting: the titles and the empty panels are drawn once; each frame restores them and
        # draws only the bones and the clock (about 5x faster than a full redraw).
        self.figure.canvas.draw()
        self._background = self.figure.canvas.copy_from_bbox(self.figure.bbox)

    @staticmethod
    def _half_extent(motion: np.ndarray) -> float:
        span = motion[..., :2].max(axis=(0, 1)) - motion[..., :2].min(axis=(0, 1))
        return 0.55 * float(span.max()) + 0.05

    def frame(self, index: int) -> np.ndarray:
        """The picture of frame ``index``: ``(H, W, 3)`` uint8."""
        for lines, motion in zip(self._lines, self.motions, strict=True):
            xy = motion[index, :, :2]
            lines.set_segments(np.stack((xy[self._bones[:, 0]], xy[self._bones[:, 1]]), axis=1))
        self._clock.set_text(f"{index / self.fps:6.2f} s")
        canvas = self.figure.canvas
        canvas.restore_region(self._background)
        for lines in self._lines:
            lines.axes.draw_artist(lines)
        self.figure.draw_artist(self._clock)
        return np.asarray(self.figure.canvas.buffer_rgba())[..., :3].copy()

    def frames(self, progress: bool = False, desc: str = "rendering") -> Iterator[np.ndarray]:
        from tqdm.auto import tqdm

        for index in tqdm(range(self.num_frames), desc=desc, unit="frame", disable=not progress):
            yield self.frame(index)

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        width, height = self.figure.canvas.get_width_height()
        return int(width), int(height)


def write_video(
    path: str | Path,
    frames: Iterator[np.ndarray] | Sequence[np.ndarray],
    size: tuple[int, int],
    fps: float = 30.0,
    audio_path: str | Path | None = None,
) -> Path:
    """Encode RGB ``frames`` (each ``(H, W, 3)`` uint8, ``size = (W, H)``) as H.264 MP4, with the
    audio file muxed in as AAC when given (cut to the video's length); atomic."""
    import imageio_ffmpeg

    if audio_path is not None and not Path(audio_path).is_file():
        raise FileNotFoundError(f"audio file not found: {audio_path}")
    with atomic_output(path) as tmp:
        writer = imageio_ffmpeg.write_frames(
            str(tmp), size, fps=fps, codec="libx264", pix_fmt_out="yuv420p", quality=7,
            macro_block_size=16, ffmpeg_log_level="error",
            audio_path=None if audio_path is None else str(audio_path),
            audio_codec=None if audio_path is None else "aac",
            output_params=["-shortest"] if audio_path is not None else None,
        )  # fmt: skip
        writer.send(None)
        try:
            for frame in frames:
                writer.send(np.ascontiguousarray(frame))
        finally:
            writer.close()
    return Path(path)


def write_speech_segment(
    audio_path: str | Path,
    out_path: str | Path,
    start_frame: int = 0,
    stop_frame: int | None = None,
    fps: float = 30.0,
) -> Path:
    """The speech under motion frames ``[start_frame, stop_frame)`` as a 16 kHz wav, so that a
    video of those frames stays in sync with its sound."""
    import soundfile

    from ..data.audio import SAMPLE_RATE, load_audio

    first = round(start_frame * SAMPLE_RATE / fps)
    last = None if stop_frame is None else round(stop_frame * SAMPLE_RATE / fps)
    with atomic_output(out_path) as tmp:
        soundfile.write(tmp, load_audio(audio_path)[first:last], SAMPLE_RATE)
    return Path(out_path)


def write_gif(
    path: str | Path, frames: Sequence[np.ndarray], fps: float = 30.0, every: int = 2
) -> Path:
    """An animated GIF of every ``every``-th frame (GIFs play at most ~50 fps; 15 fps is smooth)."""
    import imageio.v3 as iio

    kept = list(frames)[::every]
    if not kept:
        raise ValueError(f"no frames to write to {path}")
    with atomic_output(path) as tmp:
        iio.imwrite(tmp, np.stack(kept), extension=".gif", duration=1000.0 * every / fps, loop=0)
    return Path(path)


def render_video(
    path: str | Path | None,
    motions: Mapping[str, np.ndarray],
    fps: float = 30.0,
    audio_path: str | Path | None = None,
    gif_path: str | Path | None = None,
    panel_size: int = 384,
    progress: bool = False,
) -> dict[str, Path]:
    """Render ``{title: positions (T, 55, 3)}`` side by side to an MP4 at ``path`` (with the speech
    when ``audio_path`` is given) and/or a GIF at ``gif_path`` (every 2nd frame at half size);
    returns the written ``{"video": ..., "gif": ...}``."""
    if path is None and gif_path is None:
        raise ValueError("render_video needs a video path, a gif_path or both")
    renderer = SkeletonRenderer(motions, fps=fps, panel_size=panel_size)
    gif_frames: list[np.ndarray] = []

    def frames() -> Iterator[np.ndarray]:
        for index, frame in enumerate(renderer.frames(progress)):
            if gif_path is not None and index % 2 == 0:
                gif_frames.append(frame[::2, ::2])
            yield frame

    out: dict[str, Path] = {}
    if path is not None:
        out["video"] = write_video(path, frames(), renderer.size, fps, audio_path)
    else:
        for _ in frames():
            pass
    if gif_path is not None:
        out["gif"] = write_gif(gif_path, gif_frames, fps / 2, every=1)
    return out
