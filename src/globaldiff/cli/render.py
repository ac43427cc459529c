"""``globaldiff-render``: skeleton video of BEAT2 npz files, side by side, with the speech.

    globaldiff-render gt.npz generated.npz --labels "ground truth" generated --audio speech.wav \\
        --out clip.mp4 [--gif clip.gif] [--rest-joints rest_joint_position_by_speaker.mat]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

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

        motions = load_labelled_motions(args.motions, args.labels, args.rest_joints, args.speaker)
        stop = None if args.frames is None else args.start + args.frames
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
            )  # fmt: skip
    except (FileNotFoundError, KeyError, ValueError) as error:
        console.print(f"[red]error:[/red] {error}", highlight=False)
        return 2
    console.print("wrote " + ", ".join(str(p) for p in written.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
