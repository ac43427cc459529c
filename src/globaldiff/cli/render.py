"""``globaldiff-render``: skeleton video of BEAT2 npz files, side by side, with the speech.

    globaldiff-render gt.npz generated.npz --labels "ground truth" generated --audio speech.wav \\
        --out clip.mp4 [--gif clip.gif] [--rest-joints rest_joint_position_by_speaker.mat]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..utils.console import quiet_third_party

__all__ = ["load_labelled_motions", "main"]


def _size(text: str) -> tuple[int, int]:
    width, sep, height = text.lower().partition("x")
    if not sep or not width.isdigit() or not height.isdigit():
        raise argparse.ArgumentTypeError(f"--size takes WIDTHxHEIGHT, e.g. 1280x720, got {text!r}")
    return int(width), int(height)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="globaldiff-render", description=__doc__.split("\n\n")[0])
    parser.add_argument("motions", type=Path, nargs="+", help="BEAT2 npz files, one panel each")
    parser.add_argument("--labels", nargs="+", help="panel titles (default: the file names)")
    parser.add_argument("--audio", type=Path, help="speech to mux into the video")
    parser.add_argument("--out", type=Path, help="the MP4 to write")
    parser.add_argument("--gif", type=Path, help="also (or only) an animated GIF")
    parser.add_argument(
        "--rest-joints",
        type=Path,
        help="per-speaker rest joints (.mat/.npz); default: neutral body",
    )
    parser.add_argument(
        "--speaker",
        type=int,
        help="speaker id in --rest-joints (default: from each file's BEAT2 id)",
    )
    parser.add_argument("--start", type=int, default=0, help="first frame (default 0)")
    parser.add_argument("--frames", type=int, help="number of frames (default: all)")
    parser.add_argument(
        "--smplx-model", type=Path,
        help="a local SMPL-X model (file or folder): draw each body as a shaded mesh (3d view)",
    )  # fmt: skip
    parser.add_argument(
        "--view", choices=("3d", "front"), default="3d",
        help="3d: perspective cameras from the front-left and the side over a floor (default); "
        "front: the flat front view",
    )  # fmt: skip
    parser.add_argument(
        "--size", type=_size, default=(1280, 720), metavar="WxH",
        help="frame size of the 3d view (default 1280x720)",
    )  # fmt: skip
    parser.add_argument(
        "--panel-size",
        type=int,
        default=384,
        help="pixels per panel of the front view (default 384)",
    )
    return parser


def load_labelled_motions(
    paths: list[Path],
    labels: list[str] | None,
    rest_joints: Path | None,
    speaker: int | None,
):
    """``{label: positions (T, 55, 3)}`` for the npz ``paths`` (labels default to the file stems)."""
    from ..visualization import load_motion_positions

    labels = labels or [p.stem for p in paths]
    if len(labels) != len(paths):
        raise ValueError(f"{len(labels)} labels for {len(paths)} motion files")
    return {
        label: load_motion_positions(path, rest_joints, speaker)
        for label, path in zip(labels, paths, strict=True)
    }


def load_labelled_bodies(paths: list[Path], labels: list[str] | None, model: Path, frames: slice):
    """``({label: joint positions (T, 55, 3)}, {label: (vertices (T, V, 3), faces)})`` of the npz
    ``paths`` on the SMPL-X body of each file's betas (the model's joints, its skinned mesh)."""
    from ..data.beat2 import load_beat2_motion
    from ..export import SmplxMesh, posed_vertices
    from ..visualization import motion_positions

    labels = labels or [p.stem for p in paths]
    if len(labels) != len(paths):
        raise ValueError(f"{len(labels)} labels for {len(paths)} motion files")
    positions, meshes = {}, {}
    for label, path in zip(labels, paths, strict=True):
        motion = load_beat2_motion(path, expected_fps=None)
        mesh = SmplxMesh.from_model(model, motion.betas)
        poses = motion.poses.reshape(motion.num_frames, -1)[frames]
        trans, expressions = motion.trans[frames], motion.expressions[frames]
        positions[label] = motion_positions(poses, trans, mesh.joints.astype(np.float32))
        meshes[label] = (posed_vertices(mesh, poses, trans, expressions), mesh.faces)
    return positions, meshes


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    quiet_third_party()
    from rich.console import Console

    console = Console()
    if args.out is None and args.gif is None:
        console.print("[red]error:[/red] give --out clip.mp4, --gif clip.gif or both")
        return 2
    try:
        from ..visualization import render_video, write_speech_segment

        stop = None if args.frames is None else args.start + args.frames
        meshes = None
        if args.smplx_model is not None:
            motions, meshes = load_labelled_bodies(
                args.motions, args.labels, args.smplx_model, slice(args.start, stop)
            )
        else:
            motions = load_labelled_motions(
                args.motions, args.labels, args.rest_joints, args.speaker
            )
            motions = {k: v[args.start : stop] for k, v in motions.items()}
        if min(len(v) for v in motions.values()) == 0:
            raise ValueError(f"no frames to render from frame {args.start}")
        with tempfile.TemporaryDirectory() as scratch:
            audio = args.audio
            if audio is not None and (args.start or stop is not None):
                # The speech of the rendered frames only, so sound and picture stay in sync.
                audio = write_speech_segment(audio, Path(scratch) / "speech.wav", args.start, stop)
            written = render_video(
                args.out, motions, audio_path=audio, gif_path=args.gif,
                panel_size=args.panel_size, progress=True, view=args.view, size=args.size,
                meshes=meshes,
            )  # fmt: skip
    except (FileNotFoundError, KeyError, ValueError) as error:
        console.print(f"[red]error:[/red] {error}", highlight=False)
        return 2
    console.print("wrote " + ", ".join(str(p) for p in written.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
