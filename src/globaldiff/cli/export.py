"""``globaldiff-export``: BEAT2 npz motion (generated, ground truth, any method's) to BVH or glTF.

globaldiff-export MOTION [MOTION ...] --out DIR [--format bvh,glb] [--root keep|inplace|ground]
    [--units cm|m] [--fps F] [--frames START:STOP] [--rest-joints TABLE [--speaker N]]
    [--smplx-model PATH]

MOTION: BEAT2 npz files or folders of them. The skeleton: the speaker's rest joints from a
per-speaker table (the ``rest_joint_position_by_speaker.mat`` the data config reads; the speaker
from ``--speaker`` or from each file's BEAT2 id), else SMPL-X's neutral body; with ``--smplx-model`` (a local SMPL-X
model: the file, or the folder holding ``smplx/SMPLX_NEUTRAL_2020.npz``), the model's own joints for
each file's betas, and the .glb holds the skinned mesh with the expressions as morph targets. Every input is
checked before anything is written; each bad file gets one line, and the command exits 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..utils.console import quiet_third_party

__all__ = ["export_files", "main"]


def _frame_range(text: str) -> tuple[int | None, int | None]:
    start, sep, stop = text.partition(":")
    if not sep:
        raise argparse.ArgumentTypeError(
            f"--frames takes START:STOP (either may be empty), got {text!r}"
        )
    try:
        return (int(start) if start else None), (int(stop) if stop else None)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"--frames takes integers, got {text!r}") from error


def _parser() -> argparse.ArgumentParser:
    from ..export import FORMATS, ROOT_MODES, UNITS

    parser = argparse.ArgumentParser(prog="globaldiff-export", description=__doc__.split("\n\n")[0])
    parser.add_argument("motion", nargs="+", type=Path, help="BEAT2 npz files or folders of them")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument(
        "--format", default="bvh", help=f"comma-separated formats among {', '.join(FORMATS)}"
    )
    parser.add_argument("--root", choices=ROOT_MODES, default="keep",
                        help="keep the root motion, remove its horizontal part (inplace), or put "
                        "the first frame's pelvis over the origin and its feet on y = 0 (ground)")  # fmt: skip
    parser.add_argument("--units", choices=tuple(UNITS), default="cm", help="default cm")
    parser.add_argument("--fps", type=float, help="resample to this frame rate")
    parser.add_argument("--frames", type=_frame_range, metavar="START:STOP", help="a frame range")
    parser.add_argument("--rest-joints", type=Path, help="per-speaker rest joints (.mat/.npz)")
    parser.add_argument("--speaker", type=int, help="speaker id in --rest-joints")
    parser.add_argument(
        "--smplx-model", type=Path,
        help="a local SMPL-X model (file or folder): the body mesh in the .glb, and its joints",
    )  # fmt: skip
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _inputs(paths: list[Path]) -> list[Path]:
    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            found = sorted(path.glob("*.npz"))
            if not found:
                raise FileNotFoundError(f"no .npz motion files in {path}")
            files += found
        else:
            files.append(path)
    names = [f.stem for f in files]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(
            f"several inputs are named {twice}: their outputs would overwrite each other"
        )
    return files


def _rest_joints(table: Path | None, speaker: int | None, motion_path: Path):
    from ..data.beat2 import speaker_from_id
    from ..kinematics import Skeleton, load_rest_joints

    if table is None:
        return Skeleton.smplx().rest_joints.numpy()
    if speaker is None:
        try:
            speaker = speaker_from_id(motion_path.stem.removeprefix("res_"))
        except ValueError as error:
            raise ValueError(f"{error}: give --speaker for {motion_path}") from error
    return load_rest_joints(table, speaker)


def export_files(
    paths: list[Path],
    out_dir: Path,
    formats: list[str],
    settings,
    rest_joint_table: Path | None = None,
    speaker: int | None = None,
    progress: bool = True,
    smplx_model: Path | None = None,
) -> list[Path]:
    """Export every motion file of ``paths`` (files or folders) into ``out_dir``; returns the
    written files. Every input is read and checked first: a ``ValueError`` lists each bad one
    (one line each) and nothing is written."""
    from tqdm.auto import tqdm

    from ..data.beat2 import load_beat2_motion
    from ..export import FORMATS, SmplxMesh, prepare_motion, write_bvh, write_glb

    unknown = sorted(set(formats) - set(FORMATS))
    if unknown:
        raise ValueError(f"unknown formats {unknown}: choose among {list(FORMATS)}")
    if smplx_model is not None and rest_joint_table is not None:
        raise ValueError(
            "give --rest-joints or --smplx-model (whose joints the body then has), not both"
        )
    prepared, bad = [], []
    for path in _inputs(paths):
        try:
            motion = load_beat2_motion(path, expected_fps=None)
            mesh = None
            if smplx_model is not None:
                mesh = SmplxMesh.from_model(smplx_model, motion.betas)
                rest = mesh.joints
            else:
                rest = _rest_joints(rest_joint_table, speaker, path)
            poses = motion.poses.reshape(motion.num_frames, -1)
            prepared.append((path, mesh, prepare_motion(
                poses, motion.trans, rest, motion.fps, settings, motion.expressions
            )))  # fmt: skip
        except (FileNotFoundError, KeyError, ValueError) as error:
            bad.append(str(error))
    if bad:
        raise ValueError("\n".join(bad))
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for path, mesh, motion in tqdm(prepared, desc="exporting", unit="file", disable=not progress):
        if "bvh" in formats:
            written.append(write_bvh(out_dir / f"{path.stem}.bvh", motion, settings.units))
        if "glb" in formats:
            written.append(write_glb(out_dir / f"{path.stem}.glb", motion, mesh))
    return written


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    quiet_third_party()
    from ..export import ExportSettings

    start, stop = args.frames or (None, None)
    try:
        settings = ExportSettings(
            root=args.root, start=start, stop=stop, fps=args.fps, units=args.units
        )
        written = export_files(
            args.motion, args.out, [f.strip() for f in args.format.split(",") if f.strip()],
            settings, args.rest_joints, args.speaker, progress=not args.no_progress,
            smplx_model=args.smplx_model,
        )  # fmt: skip
    except (FileNotFoundError, KeyError, ValueError) as error:
        for line in str(error).splitlines():
            print(f"error: {line}", file=sys.stderr)
        return 2
    for path in written:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
