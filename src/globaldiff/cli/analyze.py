"""``globaldiff-analyze``: analyses of the representation, of generated motion and of the FGD ruler.

globaldiff-analyze error-accumulation [--npz F] [--rest-joints F --speaker N] --out DIR
globaldiff-analyze fingertip-trajectory --motion local=L.npz --motion global=G.npz --out fig.png [--csv F]
globaldiff-analyze fgd-ruler --out DIR [--split val] [evaluator_ckpt_path=E|auto] [data=...]
globaldiff-analyze model-error-depth --checkpoint local=A.ckpt --checkpoint full=B.ckpt --out DIR
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from ..utils.console import quiet_third_party


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="globaldiff-analyze", description=__doc__.split("\n\n")[0]
    )
    commands = parser.add_subparsers(dest="command", required=True)
    err = commands.add_parser(
        "error-accumulation",
        help="position/orientation error vs tree depth under rotation noise, local vs global",
        description="Perturb every joint rotation by the same small random rotation in local and in "
        "global representation; write error_accumulation.csv and error_accumulation.png to --out.",
    )
    err.add_argument(
        "--npz", type=Path, help="a BEAT2 smplxflame_30 npz (default: built-in motion)"
    )
    err.add_argument(
        "--rest-joints", type=Path, help="rest joints: per-speaker .mat/.npz, or a (55, 3) .npy"
    )
    err.add_argument(
        "--speaker", type=int, help="speaker id in --rest-joints (default: from the npz id)"
    )
    err.add_argument("--out", type=Path, required=True, help="output folder")
    err.add_argument(
        "--noise-deg", type=float, default=2.0, help="perturbation angle per joint (default 2)"
    )
    err.add_argument("--trials", type=int, default=4, help="noise draws per frame (default 4)")
    err.add_argument("--max-frames", type=int, help="analyse only the first N frames")
    err.add_argument("--seed", type=int, default=0)
    tip = commands.add_parser(
        "fingertip-trajectory",
        help="the paper's Figure 6: a fingertip's path over 300 frames, local vs global model",
        description="Plot the right middle fingertip (or --joint) of each BEAT2 npz over --frames "
        "frames, relative to the pelvis, with each trajectory's mean acceleration.",
    )
    tip.add_argument(
        "--motion", action="append", required=True, metavar="LABEL=NPZ",
        help="a labelled motion file, e.g. local=gen_local.npz (repeat for each curve)",
    )  # fmt: skip
    tip.add_argument("--out", type=Path, help="the figure (.png, .pdf, .svg)")
    tip.add_argument(
        "--csv", type=Path,
        help="each motion's mean acceleration (m/s²) as label,mean_acceleration_m_s2 rows",
    )  # fmt: skip
    tip.add_argument("--joint", default="right_middle3", help="SMPL-X joint name")
    tip.add_argument("--start", type=int, default=0)
    tip.add_argument("--frames", type=int, default=300)
    tip.add_argument("--rest-joints", type=Path, help="per-speaker rest joints (.mat/.npz)")
    tip.add_argument("--speaker", type=int, help="speaker id in --rest-joints")
    ruler = commands.add_parser(
        "fgd-ruler",
        help="the FGD ruler's self-check: FGD against the ground truth for known perturbations",
        description="FGD (with 95%% intervals) of the split's ground truth against its own halves, "
        "other recordings, a time shift, rotation noise (local and global, sigma 0.01/0.03/0.1) "
        "and the mean pose; writes fgd_ruler.csv and fgd_ruler.png to --out. Trailing key=value "
        "arguments are globaldiff-eval overrides (data=, data.root=, evaluator_ckpt_path=, ...).",
    )
    ruler.add_argument("--out", type=Path, required=True, help="output folder")
    ruler.add_argument("--split", default="val", choices=("val", "test"))
    ruler.add_argument("--seed", type=int, default=0, help="noise seed")
    ruler.add_argument("overrides", nargs="*", metavar="KEY=VALUE")
    depth = commands.add_parser(
        "model-error-depth",
        help="error accumulation in trained models: joint position error vs tree depth",
        description="Each checkpoint generates held-out windows from their true seed, speech and "
        "speaker; each joint's pelvis-relative position error against the recording, by depth in "
        "the tree, with a 95%% t-interval over the checkpoints of one label (its seeds). Writes "
        "model_error_depth.csv, model_error_joints.csv and model_error_depth.png to --out, with the "
        "reference of each window's last seed frame held still (a model that does not move), and "
        "model_error_levels.csv: the same windows' error at each constraint level (joint "
        "positions, virtual anchors, bone-pair cosines, global rotations), and "
        "model_error_level_steps.csv: each label's change at each level from the label before it "
        "(given order; Welch's 95%% interval and p over checkpoints, Holm-adjusted). "
        "Trailing key=value arguments are globaldiff-eval overrides (paths.root_dir=, data=, ...).",
    )
    depth.add_argument(
        "--checkpoint", action="append", required=True, metavar="LABEL=CKPT",
        help="a labelled generator checkpoint; repeat a label for its seeds",
    )  # fmt: skip
    depth.add_argument("--out", type=Path, required=True, help="output folder")
    depth.add_argument("--split", default="test", choices=("val", "test"))
    depth.add_argument("--windows", type=int, default=64, help="held-out windows (default 64)")
    depth.add_argument("--batch-size", type=int, default=16)
    depth.add_argument("--seed", type=int, default=0, help="sampling seed")
    depth.add_argument("overrides", nargs="*", metavar="KEY=VALUE")
    return parser


def _model_error_depth(args: argparse.Namespace, console) -> int:
    import numpy as np
    import torch
    from hydra.utils import instantiate
    from rich.table import Table
    from torch.utils.data import DataLoader, Subset

    from ..analysis.model_error import (
        HELD_SEED,
        LEVELS,
        depth_profiles,
        generated_level_errors,
        held_seed_level_errors,
        level_steps,
        level_summaries,
        plot_depth_profiles,
        write_depth_csv,
        write_level_steps_csv,
        write_levels_csv,
    )
    from ..config import load_config
    from ..kinematics import Skeleton
    from ..lightning import GlobalDiffModule
    from ..utils import atomic_output

    try:
        pairs = [c.split("=", 1) for c in args.checkpoint]
        if any(len(p) != 2 for p in pairs):
            raise ValueError("each --checkpoint is LABEL=CKPT, e.g. --checkpoint local=last.ckpt")
        for _, path in pairs:
            if not Path(path).is_file():
                raise FileNotFoundError(f"no checkpoint at {path}")
        cfg = load_config(
            [*args.overrides, f"split={args.split}"], "eval", run_dir=args.out / "eval"
        )
        audio = instantiate(cfg.audio)
        datasets = {}
        levels: dict[str, list] = {}
        for label, path in pairs:
            module = GlobalDiffModule.load_for_sampling(path, map_location="cpu").eval()
            kind = module.representation.kind
            if kind not in datasets:
                data = instantiate(cfg.data, representation=kind, audio=audio)
                data.setup("test")
                if args.split not in data.datasets:
                    raise ValueError(f"no {args.split} split in this data")
                windows = data.datasets[args.split]
                count = min(args.windows, len(windows))
                chosen = np.linspace(0, len(windows) - 1, count).round().astype(int)
                datasets[kind] = Subset(windows, sorted(set(chosen.tolist())))
            loader = DataLoader(datasets[kind], batch_size=args.batch_size, shuffle=False)
            torch.manual_seed(args.seed)
            levels.setdefault(label, []).append(
                generated_level_errors(module, loader, seed=args.seed)
            )
            console.print(f"{label}: {path} ({kind}, {len(datasets[kind])} windows)")
    except (FileNotFoundError, KeyError, ValueError) as error:
        console.print(f"[red]error:[/red] {error}", highlight=False, soft_wrap=True)
        return 2
    # The reference of a model that does not move: each window's last seed frame held still.
    kind, windows = next(iter(datasets.items()))
    from ..representation import MotionRepresentation

    levels[HELD_SEED] = [
        held_seed_level_errors(
            DataLoader(windows, batch_size=args.batch_size, shuffle=False),
            MotionRepresentation(kind),
            int(module.hparams.seed_frames),
        )
    ]
    errors = {label: [run.joints_m for run in runs] for label, runs in levels.items()}
    profiles = depth_profiles(errors)
    summaries = level_summaries(levels)
    levels_path = write_levels_csv(summaries, args.out / "model_error_levels.csv")
    steps = level_steps(summaries)
    steps_path = write_level_steps_csv(steps, args.out / "model_error_level_steps.csv")
    csv_path = write_depth_csv(profiles, args.out / "model_error_depth.csv")
    names = Skeleton.smplx().names
    depth_of = Skeleton.smplx().depth
    with atomic_output(args.out / "model_error_joints.csv") as tmp, tmp.open("w") as handle:
        handle.write("label,checkpoint,joint,name,depth,error_m\n")
        for label, arrays in errors.items():
            for k, array in enumerate(arrays):
                for j, value in enumerate(array):
                    handle.write(f"{label},{k},{j},{names[j]},{depth_of[j]},{value:.6g}\n")
    title = f"{args.split} split, {len(next(iter(datasets.values())))} windows, pelvis-relative"
    png_path = plot_depth_profiles(profiles, args.out / "model_error_depth.png", title=title)
    table = Table(title="position error by depth (cm, 95% interval over checkpoints)")
    table.add_column("depth", justify="right")
    for p in profiles:
        table.add_column(f"{p.label} (n={p.checkpoints})", justify="right")
    for d in profiles[0].depth:
        table.add_row(
            str(int(d)),
            *(
                f"{100 * p.mean[d]:.2f} [{100 * p.low[d]:.2f}, {100 * p.high[d]:.2f}]"
                for p in profiles
            ),
        )
    console.print(table)
    scale = {"m": (100.0, "cm"), "L1": (1.0, "L1"), "deg": (1.0, "deg")}
    by_key = {(x.label, x.level): x for x in summaries}
    table = Table(title="error at each constraint level (95% interval over checkpoints)")
    table.add_column("label")
    for _, name, unit in LEVELS:
        table.add_column(f"{name} ({scale[unit][1]})", justify="right")
    for label in levels:
        cells = []
        for _, name, unit in LEVELS:
            summary = by_key[label, name]
            factor = scale[unit][0]
            cells.append(
                f"{factor * summary.mean:.3g} [{factor * summary.low:.3g}, {factor * summary.high:.3g}]"
            )
        table.add_row(label, *cells)
    console.print(table)
    if steps:
        table = Table(
            title="change at each level from the label above (95% Welch interval, p, Holm)"
        )
        table.add_column("step")
        for _, name, unit in LEVELS:
            table.add_column(f"{name} ({scale[unit][1]})", justify="right")
        for label, previous in dict.fromkeys((s.label, s.previous) for s in steps):
            cells = []
            for step in (s for s in steps if (s.label, s.previous) == (label, previous)):
                factor = scale[step.unit][0]
                cell = f"{factor * step.delta:+.3g}"
                if step.low is not None:
                    cell += f" [{factor * step.low:+.3g}, {factor * step.high:+.3g}]"
                    cell += f" p={step.p:.2g} Holm {step.p_holm:.2g}"
                cells.append(cell)
            table.add_row(f"{label} vs {previous}", *cells)
        console.print(table)
    console.print(f"wrote {csv_path}, {levels_path}, {steps_path} and {png_path}")
    return 0


def _fgd_ruler(args: argparse.Namespace, console) -> int:
    from hydra.utils import instantiate
    from rich.table import Table

    from ..analysis.fgd_ruler import fgd_ruler, plot_ruler, write_ruler_csv
    from ..config import load_config
    from ..evaluation import MetricSettings
    from ..lightning.evaluation import load_evaluator, mean_pose_frame
    from ..representation import MotionRepresentation
    from .eval import _resolve_pretrained

    try:
        cfg = load_config(
            [*args.overrides, f"split={args.split}"], "eval", run_dir=args.out / "eval"
        )
        evaluator_path = _resolve_pretrained(cfg)
        if evaluator_path is None:
            raise ValueError("the ruler needs an evaluator: evaluator_ckpt_path=auto or a path")
        evaluator = load_evaluator(evaluator_path)
        representation = MotionRepresentation("global")
        data = instantiate(cfg.data, representation="global", audio=instantiate(cfg.audio))
        data.setup("test")
        recordings = data.recordings(args.split)
        other = "test" if args.split == "val" else "val"
        other_split = data.recordings(other) if other in data.cache.splits else None
        settings = MetricSettings.from_config(cfg.metrics)
        probes = fgd_ruler(
            evaluator, recordings, representation, mean_pose_frame(data.stats["motion_mean"]),
            other_split=other_split, seed=args.seed, interval=settings.interval,
            block_seconds=settings.block_seconds,
        )  # fmt: skip
    except (FileNotFoundError, KeyError, ValueError) as error:
        console.print(f"[red]error:[/red] {error}", highlight=False, soft_wrap=True)
        return 2
    title = f"FGD ruler, {args.split} split ({len(recordings)} recordings), {evaluator_path}"
    csv_path = write_ruler_csv(probes, args.out / "fgd_ruler.csv")
    png_path = plot_ruler(probes, args.out / "fgd_ruler.png", title=f"FGD ruler, {args.split}")
    table = Table(title=title)
    for column in ("probe", "FGD", "95% interval", "rows"):
        table.add_column(column, justify="right")
    for p in probes:
        interval = "-" if p.fgd_lo is None else f"[{p.fgd_lo:.4g}, {p.fgd_hi:.4g}]"
        table.add_row(p.probe, f"{p.fgd:.4g}", interval, str(p.rows))
    console.print(table)
    by_name = {p.probe: p.fgd for p in probes}
    for floor in ("other split", "halves"):
        if "mean pose" in by_name and by_name.get(floor):
            console.print(
                f"mean pose / {floor}: {by_name['mean pose'] / by_name[floor]:.1f}x (how far the "
                "ruler puts a still pose, in units of real motion's own floor)"
            )
    summary = evaluator.validation_summary
    if summary:
        console.print(f"evaluator validation: {summary}")
    console.print(f"wrote {csv_path} and {png_path}")
    return 0


def _fingertip_trajectory(args: argparse.Namespace, console) -> int:
    from ..kinematics import SMPLX_JOINT_NAMES
    from ..utils import atomic_output
    from ..visualization import mean_acceleration, plot_fingertip_trajectories
    from .render import load_labelled_motions

    try:
        pairs = [m.split("=", 1) for m in args.motion]
        if any(len(p) != 2 for p in pairs):
            raise ValueError("each --motion is LABEL=NPZ, e.g. --motion global=generated.npz")
        if args.joint not in SMPLX_JOINT_NAMES:
            raise ValueError(f"unknown joint {args.joint!r}; SMPL-X joints: {SMPLX_JOINT_NAMES}")
        joint = SMPLX_JOINT_NAMES.index(args.joint)
        motions = load_labelled_motions(
            [Path(p) for _, p in pairs], [label for label, _ in pairs], args.rest_joints,
            args.speaker,
        )  # fmt: skip
        if args.out is None and args.csv is None:
            raise ValueError("nothing to write: give --out FIGURE, --csv TABLE, or both")
        if args.out is not None:
            plot_fingertip_trajectories(motions, args.out, joint, args.start, args.frames)
    except (FileNotFoundError, KeyError, ValueError) as error:
        console.print(f"[red]error:[/red] {error}", highlight=False, soft_wrap=True)
        return 2
    window = slice(args.start, args.start + args.frames)
    accelerations = {
        label: mean_acceleration(positions[window, joint] - positions[window, 0])
        for label, positions in motions.items()
    }
    for label, acceleration in accelerations.items():
        console.print(f"{label}: mean acceleration {acceleration:.2f} m/s²")
    if args.csv is not None:
        with atomic_output(args.csv) as tmp, open(tmp, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["label", "mean_acceleration_m_s2"])
            writer.writerows((label, f"{a:.6g}") for label, a in accelerations.items())
    console.print("wrote " + " and ".join(str(p) for p in (args.out, args.csv) if p is not None))
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    quiet_third_party()
    from rich.console import Console
    from rich.table import Table

    from ..analysis import run_error_accumulation

    console = Console()
    if args.command == "fingertip-trajectory":
        return _fingertip_trajectory(args, console)
    if args.command == "fgd-ruler":
        return _fgd_ruler(args, console)
    if args.command == "model-error-depth":
        return _model_error_depth(args, console)
    try:
        result, csv_path, png_path = run_error_accumulation(
            out_dir=args.out,
            npz=args.npz,
            rest_joints=args.rest_joints,
            speaker=args.speaker,
            noise_deg=args.noise_deg,
            trials=args.trials,
            max_frames=args.max_frames,
            seed=args.seed,
        )
    except (FileNotFoundError, KeyError, ValueError) as error:
        console.print(f"[red]error:[/red] {error}", highlight=False, soft_wrap=True)
        return 2
    table = Table(title=f"error vs depth ({result.source}, {result.noise_deg:g} deg noise)")
    for column in ("depth", "joints", "local (mm)", "global (mm)", "local (deg)", "global (deg)"):
        table.add_column(column, justify="right")
    per_depth = [
        result.by_depth(v)
        for v in (
            result.local_error_m,
            result.global_error_m,
            result.local_orientation_error_deg,
            result.global_orientation_error_deg,
        )
    ]
    for d in range(len(per_depth[0])):
        table.add_row(
            str(d), str(int((result.depth == d).sum())),
            f"{1000 * per_depth[0][d]:.2f}", f"{1000 * per_depth[1][d]:.2f}",
            f"{per_depth[2][d]:.2f}", f"{per_depth[3][d]:.2f}",
        )  # fmt: skip
    console.print(table)
    local_tip, global_tip = result.fingertips()
    console.print(
        f"fingertips: local {1000 * local_tip:.2f} mm, global {1000 * global_tip:.2f} mm "
        f"({local_tip / global_tip:.1f}x)"
    )
    console.print(f"wrote {csv_path} and {png_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
