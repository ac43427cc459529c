"""Skeleton videos of SMPL-X motion: any BEAT2 npz, or several side by side (ground truth | generated).

Two views: :class:`PerspectiveRenderer` (the default, 1280x720): each motion seen by a perspective
camera from the front-left and one from its left side, bones thicker and brighter the nearer they
are and drawn far to near, over a floor grid with the root's shadow, so depth motion (most of a
pointing or beat gesture) shows; and :class:`SkeletonRenderer`, the flat front view.

Joint positions come from :mod:`globaldiff.kinematics` (the one home of the body maths); drawing is
matplotlib (Agg, one figure reused for every frame, only the line data changes); encoding is
imageio-ffmpeg (H.264 in MP4, the speech muxed in as AAC), and GIFs go through imageio's pillow
plugin. Every output is written to a temporary file and renamed, so a video is whole or absent.

    from globaldiff.visualization import render_video, motion_positions
    render_video("clip.mp4", {"ground truth": gt, "generated": gen}, audio_path="speech.wav")
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..kinematics import SMPLX_JOINT_GROUPS, SMPLX_PARENTS, Skeleton, load_rest_joint_table
from ..representation import MotionRepresentation
from ..utils.io import atomic_output

__all__ = [
    "VIEWS",
    "PerspectiveRenderer",
    "SkeletonRenderer",
    "load_motion_positions",
    "motion_positions",
    "render_video",
    "write_gif",
    "write_speech_segment",
    "write_video",
]

VIEWS = ("3d", "front")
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


class _Frames:
    """What every renderer gives: ``frame(index)``, all frames (with a progress bar) and the size."""

    num_frames: int

    def frame(self, index: int) -> np.ndarray:
        raise NotImplementedError

    def frames(self, progress: bool = False, desc: str = "rendering") -> Iterator[np.ndarray]:
        from tqdm.auto import tqdm

        for index in tqdm(range(self.num_frames), desc=desc, unit="frame", disable=not progress):
            yield self.frame(index)

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        width, height = self.figure.canvas.get_width_height()
        return int(width), int(height)


class SkeletonRenderer(_Frames):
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

        self.titles, self.motions = _checked_motions(motions)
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


_FOOT_JOINTS = [7, 8, 10, 11]


@dataclass(frozen=True)
class _Camera:
    """A pinhole camera looking at ``target`` from ``azimuth`` degrees about ``y`` (0: from the
    front, ``+z``, where SMPL-X bodies face; 90: from their left, ``+x``) and ``elevation``."""

    target: np.ndarray
    distance: float
    azimuth: float
    elevation: float
    fov: float = 40.0

    def __post_init__(self) -> None:
        a, e = np.radians(self.azimuth), np.radians(self.elevation)
        direction = np.array([np.sin(a) * np.cos(e), np.sin(e), np.cos(a) * np.cos(e)])
        position = self.target + self.distance * direction
        forward = -direction
        right = np.cross(forward, [0.0, 1.0, 0.0])
        right /= np.linalg.norm(right)
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "axes", np.stack((right, np.cross(right, forward), forward)))

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points ``(..., 3)`` -> screen ``(..., 2)`` (the vertical field of view spans
        [-1, 1]) and depth ``(...)`` along the view."""
        local = (points - self.position) @ self.axes.T
        depth = np.maximum(local[..., 2], 1e-3)
        return local[..., :2] / depth[..., None] / np.tan(np.radians(self.fov) / 2), depth


class PerspectiveRenderer(_Frames):
    """Draw position sequences ``(T, 55, 3)`` side by side, each from two perspective cameras
    (front-left and left side) over a floor grid with the root's shadow: ``(H, W, 3)`` uint8
    frames of ``size`` pixels (default 1280x720, rounded up to multiples of 16 for H.264).

    All panels share one camera distance, so the bodies have the same scale; each camera looks at
    its motion's mean root and stays fixed over the clip, so translation shows. Nearer bones are
    drawn thicker and more saturated, and after the farther ones.

    ``meshes``: ``{title: (vertices (T, V, 3), faces (F, 3))}`` for the motions to draw as a
    shaded surface instead of bones (a skinned SMPL-X body: ``globaldiff.export.posed_vertices``):
    back faces culled, the others flat-shaded by a light from the camera's upper left and painted
    far to near (a painter's algorithm, on the CPU, no OpenGL).
    """

    # (name, azimuth, elevation, share of the motion's width): the side view needs less width.
    CAMERAS = (("front-left", 35.0, 12.0, 3), ("side", 90.0, 6.0, 2))

    def __init__(
        self, motions: Mapping[str, np.ndarray], fps: float = 30.0,
        size: tuple[int, int] = (1280, 720), dpi: int = 96,
        meshes: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> None:  # fmt: skip
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection, PolyCollection
        from matplotlib.colors import to_rgb
        from matplotlib.figure import Figure
        from matplotlib.patches import Polygon

        self.titles, self.motions = _checked_motions(motions)
        meshes = dict(meshes or {})
        unknown = sorted(set(meshes) - set(self.titles))
        if unknown:
            raise ValueError(f"meshes for {unknown}, which are not among the motions {self.titles}")
        self.num_frames = min(len(m) for m in self.motions)
        self.fps = fps
        width, height = (-(-int(v) // 16) * 16 for v in size)
        panels = len(self.motions) * len(self.CAMERAS)
        self.figure = Figure(figsize=(width / dpi, height / dpi), dpi=dpi, facecolor="white")
        FigureCanvasAgg(self.figure)
        self.figure.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.94, wspace=0.0)
        shares = [share for *_, share in self.CAMERAS]
        panel_widths = [width / len(self.motions) * share / sum(shares) for share in shares]
        aspects = [w / (height * 0.94) for w in panel_widths]
        grid = self.figure.add_gridspec(1, panels, width_ratios=shares * len(self.motions))
        fov = 40.0
        self._bones = np.array([(SMPLX_PARENTS[c], c) for c in range(1, len(SMPLX_PARENTS))])
        self._colours = np.array([to_rgb(c) for c in _bone_colours()])
        views = []
        for motion in self.motions:
            root = motion[:, 0]
            floor = float(motion[:, _FOOT_JOINTS, 1].min())
            top = float(motion[..., 1].max())
            target = np.array([root[:, 0].mean(), 0.5 * (floor + top), root[:, 2].mean()])
            views.append((motion, floor, target))

        # One distance for every panel (one scale): the nearest at which every camera sees its
        # whole clip within 92% of its panel (bisection on the projected extent).
        def fits(distance: float) -> bool:
            for motion, _, target in views:
                points = motion[:: max(1, len(motion) // 200)].reshape(-1, 3)
                for (_, azimuth, elevation, _), aspect in zip(self.CAMERAS, aspects, strict=True):
                    screen, depth = _Camera(target, distance, azimuth, elevation, fov).project(
                        points
                    )
                    if depth.min() < 0.3 or np.abs(screen[:, 0]).max() > 0.92 * aspect:
                        return False
                    if np.abs(screen[:, 1]).max() > 0.92:
                        return False
            return True

        near, far = 0.5, 50.0
        for _ in range(30):
            middle = 0.5 * (near + far)
            near, far = (near, middle) if fits(middle) else (middle, far)
        distance = far
        self._panels = []
        for title, (motion, floor, target) in zip(self.titles, views, strict=True):
            extent = float(np.ptp(motion[..., [0, 2]].reshape(-1, 2), axis=0).max()) + 1.0
            for (view, azimuth, elevation, _), aspect in zip(self.CAMERAS, aspects, strict=True):
                axes = self.figure.add_subplot(grid[0, len(self._panels)])
                axes.set_xlim(-aspect, aspect)
                axes.set_ylim(-1.0, 1.0)
                axes.set_axis_off()
                axes.set_title(f"{title} · {view}", fontsize=11)
                camera = _Camera(target, distance, azimuth, elevation, fov)
                self._draw_floor(axes, camera, target, floor, extent)
                shadow = Polygon(np.zeros((24, 2)), closed=True, facecolor="0.35", alpha=0.35,
                                 edgecolor="none", animated=True)  # fmt: skip
                axes.add_patch(shadow)
                mesh = meshes.get(title)  # (vertices (T, V, 3), faces (F, 3)) or None: bones
                if mesh is not None:
                    lines = PolyCollection([], edgecolors="none", animated=True)
                else:
                    lines = LineCollection([], capstyle="round", animated=True)
                axes.add_collection(lines)
                self._panels.append((motion, camera, floor, shadow, lines, distance, mesh))
        self._clock = self.figure.text(0.005, 0.005, "", fontsize=9, color="0.4", animated=True)
        self.figure.canvas.draw()
        self._background = self.figure.canvas.copy_from_bbox(self.figure.bbox)

    @staticmethod
    def _draw_surface(polys, camera: _Camera, vertices, faces, index: int) -> None:
        triangles = np.asarray(vertices[index], dtype=np.float64)[faces]  # (F, 3, 3)
        normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
        centres = triangles.mean(axis=1)
        facing = np.einsum("fa,fa->f", normals, camera.position - centres) > 0
        triangles, normals, centres = triangles[facing], normals[facing], centres[facing]
        screen, depth = camera.project(triangles)
        order = np.argsort(-depth.mean(axis=1))  # far to near
        light = camera.axes[0] * -0.4 + camera.axes[1] * 0.6 - camera.axes[2]
        light /= np.linalg.norm(light)
        shade = 0.35 + 0.65 * np.clip(normals[order] @ light, 0.0, 1.0)
        polys.set_verts(screen[order])
        polys.set_facecolor(shade[:, None] * np.array([0.62, 0.70, 0.86]))

    @staticmethod
    def _draw_floor(axes, camera: _Camera, target: np.ndarray, floor: float, extent: float) -> None:
        """A 0.5 m grid on the floor around the target, the lines in front of the camera only."""
        from matplotlib.collections import LineCollection

        half = 0.5 * np.ceil(extent + 1.0)
        ticks = np.arange(-half, half + 1e-6, 0.5)
        samples = np.linspace(-half, half, 41)
        segments = []
        for tick in ticks:
            for along_x in (True, False):
                xs = target[0] + (samples if along_x else np.full_like(samples, tick))
                zs = target[2] + (np.full_like(samples, tick) if along_x else samples)
                points = np.stack((xs, np.full_like(xs, floor), zs), axis=-1)
                screen, depth = camera.project(points)
                keep = depth > 0.2
                if keep.sum() > 1:
                    segments.append(screen[keep])
        axes.add_collection(LineCollection(segments, colors="0.82", linewidths=0.8, zorder=0))

    def frame(self, index: int) -> np.ndarray:
        """The picture of frame ``index``: ``(H, W, 3)`` uint8."""
        circle = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        for motion, camera, floor, shadow, lines, distance, mesh in self._panels:
            joints = motion[index]
            ring = np.stack(
                (
                    joints[0, 0] + 0.22 * np.cos(circle),
                    np.full(24, floor),
                    joints[0, 2] + 0.22 * np.sin(circle),
                ),
                axis=-1,
            )
            shadow.set_xy(camera.project(ring)[0])
            if mesh is not None:
                self._draw_surface(lines, camera, *mesh, index)
                continue
            screen, depth = camera.project(joints)
            bone_depth = 0.5 * (depth[self._bones[:, 0]] + depth[self._bones[:, 1]])
            order = np.argsort(-bone_depth)  # far to near
            # -1 half a metre behind the target, +1 half a metre in front of it
            nearness = np.clip((distance - bone_depth[order]) / 0.5, -1.0, 1.0)
            fade = 0.55 * np.clip(-nearness, 0.0, 1.0)[:, None]  # far bones fade towards white
            lines.set_segments(
                np.stack((screen[self._bones[order, 0]], screen[self._bones[order, 1]]), axis=1)
            )
            lines.set_colors(self._colours[order] * (1 - fade) + fade)
            lines.set_linewidths(3.0 * (1.0 + 0.6 * nearness))
        self._clock.set_text(f"{index / self.fps:6.2f} s")
        canvas = self.figure.canvas
        canvas.restore_region(self._background)
        for _, _, _, shadow, lines, *_ in self._panels:
            lines.axes.draw_artist(shadow)
            lines.axes.draw_artist(lines)
        self.figure.draw_artist(self._clock)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _checked_motions(motions: Mapping[str, np.ndarray]) -> tuple[list[str], list[np.ndarray]]:
    if not motions:
        raise ValueError("nothing to render: give at least one motion")
    titles = list(motions)
    arrays = [np.asarray(m, dtype=np.float32) for m in motions.values()]
    for title, motion in zip(titles, arrays, strict=True):
        if motion.ndim != 3 or motion.shape[1:] != (len(SMPLX_PARENTS), 3):
            raise ValueError(f"{title!r}: positions must be (T, 55, 3), got {motion.shape}")
        if not np.isfinite(motion).all():
            raise ValueError(f"{title!r}: positions contain NaN or infinite values")
    return titles, arrays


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
    view: str = "3d",
    size: tuple[int, int] = (1280, 720),
    meshes: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> dict[str, Path]:
    """Render ``{title: positions (T, 55, 3)}`` side by side to an MP4 at ``path`` (with the speech
    when ``audio_path`` is given) and/or a GIF at ``gif_path`` (every 2nd frame at half size);
    returns the written ``{"video": ..., "gif": ...}``. ``view``: ``"3d"``
    (:class:`PerspectiveRenderer`, frames of ``size``) or ``"front"`` (:class:`SkeletonRenderer`,
    square panels of ``panel_size``); ``meshes``: the motions to draw as shaded bodies (3d only,
    see :class:`PerspectiveRenderer`)."""
    if path is None and gif_path is None:
        raise ValueError("render_video needs a video path, a gif_path or both")
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
    renderer = (
        PerspectiveRenderer(motions, fps=fps, size=size, meshes=meshes)
        if view == "3d"
        else SkeletonRenderer(motions, fps=fps, panel_size=panel_size)
    )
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
