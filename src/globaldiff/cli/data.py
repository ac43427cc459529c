"""``globaldiff-data``: make and check corpora.

globaldiff-data synthetic --out DIR [--speakers N] [--minutes M] [--eval-minutes E|none] [--seed S]
                          [--overwrite]
globaldiff-data inspect ROOT [--speakers all|2|2,4] [--window 60] [--stride 20] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path
from typing import Any

from ..utils.console import quiet_third_party


def _speakers(text: str) -> str | list[int]:
    if text == "all":
        return "all"
    try:
        return [int(s) for s in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"speakers must be 'all' or comma-separated ids, got {text!r}"
        ) from None


def _eval_minutes(text: str) -> float | None:
    if text.lower() == "none":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"eval-minutes must be a number or 'none', got {text!r}"
        ) from None


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="globaldiff-data", description="Make and check BEAT2-layout corpora."
    )
    commands = parser.add_subparsers(dest="command", required=True)
    syn = commands.add_parser(
        "synthetic", help="write the built-in synthetic corpus in BEAT2's layout"
    )
    syn.add_argument("--out", type=Path, required=True, help="corpus root to create")
    syn.add_argument("--speakers", type=int, default=4)
    syn.add_argument(
        "--minutes",
        type=float,
        default=6.0,
        help="duration the train / val / test plan is made for (default 6); with --eval-minutes, "
        "train and additional keep what it gives them",
    )
    syn.add_argument(
        "--eval-minutes",
        type=_eval_minutes,
        default=4.0,
        help="minutes of val and of test each, over all speakers, in recordings of at most about "
        "30 s (default 4, as the built-in corpus of conf/data/synthetic.yaml); 'none': 15 %% of "
        "each speaker's time",
    )
    syn.add_argument("--seed", type=int, default=0)
    syn.add_argument("--overwrite", action="store_true", help="replace an existing corpus at --out")
    ins = commands.add_parser(
        "inspect", help="validate every file of a corpus and count recordings and windows"
    )
    ins.add_argument("root", type=Path, help="corpus root (the folder with train_test_split.csv)")
    ins.add_argument(
        "--speakers", type=_speakers, default="all", help="'all' or ids, e.g. 2 or 2,4"
    )
    ins.add_argument("--window", type=int, default=60, help="window length in frames (default 60)")
    ins.add_argument("--stride", type=int, default=20, help="window hop in frames (default 20)")
    ins.add_argument("--fps", type=float, default=30.0)
    ins.add_argument(
        "--duration-tolerance", type=float, default=1.0, help="allowed audio/motion mismatch (s)"
    )
    ins.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def inspect_corpus(
    root: Path, speakers: str | list[int] = "all", window: int = 60, stride: int = 20,
    fps: float = 30.0, duration_tolerance_s: float = 1.0, progress: bool = True,
) -> dict[str, Any]:  # fmt: skip
    """Check every selected file (the reader's checks, headers only for audio) and summarise."""
    from tqdm.auto import tqdm

    from ..data.beat2 import SPLIT_TYPES, check_recording, select_recordings
    from ..data.windows import window_starts

    splits = ("train", "val", "test")
    entries = select_recordings(root, speakers, splits, use_additional=False)
    with contextlib.suppress(ValueError):  # raised when the selection has no additional recordings
        entries += select_recordings(root, speakers, ("train",), use_additional=True)
    seen, unique = set(), []
    for entry in entries:
        if entry.id not in seen:
            seen.add(entry.id)
            unique.append(entry)
    frames: dict[str, list[int]] = {t: [] for t in SPLIT_TYPES}
    for entry in tqdm(unique, desc="checking", unit="file", disable=not progress):
        frames[entry.source_type].append(check_recording(entry, fps, duration_tolerance_s))
    total = sum(sum(v) for v in frames.values())
    return {
        "root": str(root),
        "recordings": {t: len(v) for t, v in frames.items() if v},
        "speakers": sorted({e.speaker for e in unique}),
        "frames": total,
        "seconds": total / fps,
        "windows": {t: len(window_starts(v, window, stride)) for t, v in frames.items() if v},
        "window": window,
        "stride": stride,
        "speakers_per_split": {
            t: sorted({e.speaker for e in unique if e.source_type == t})
            for t, v in frames.items()
            if v
        },
    }


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    quiet_third_party()
    from rich.console import Console

    console = Console(stderr=args.command == "inspect" and args.json)
    try:
        if args.command == "synthetic":
            from ..data.synthetic import write_synthetic_beat2

            root = write_synthetic_beat2(
                args.out,
                speakers=args.speakers,
                minutes=args.minutes,
                seed=args.seed,
                overwrite=args.overwrite,
                eval_minutes=args.eval_minutes,
            )
            console.print(f"wrote a synthetic BEAT2 corpus to {root}")
            return 0
        summary = inspect_corpus(
            args.root,
            args.speakers,
            args.window,
            args.stride,
            args.fps,
            args.duration_tolerance,
            progress=not args.json,
        )
    except (FileNotFoundError, FileExistsError, KeyError, ValueError) as error:
        console.print(f"[red]error:[/red] {error}", highlight=False, soft_wrap=True)
        return 2
    if args.json:
        print(json.dumps(summary))
        return 0
    from rich.table import Table

    table = Table(
        title=f"{summary['root']}: {summary['seconds'] / 60:.1f} min, {summary['frames']} frames"
    )
    for column in (
        "split",
        "recordings",
        "speakers",
        f"windows ({summary['window']}/{summary['stride']})",
    ):
        table.add_column(column, justify="right")
    for split, count in summary["recordings"].items():
        speakers = ",".join(str(s) for s in summary["speakers_per_split"][split])
        table.add_row(split, str(count), speakers, str(summary["windows"][split]))
    console.print(table)
    console.print("every file passed its checks")
    return 0


if __name__ == "__main__":
    sys.exit(main())
