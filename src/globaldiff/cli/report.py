"""``globaldiff-report``: the paper's ablation table from a multirun of ``globaldiff-train`` jobs.

    globaldiff-report MULTIRUN_DIR [--split test|val] [--out DIR]

Reads every ``<job>/results.json`` below MULTIRUN_DIR, groups the jobs by configuration (ignoring
the seed), prints the table (mean ± std over seeds) and writes ``ablation.md``, ``ablation.csv``
and ``ablation.png`` to MULTIRUN_DIR (or --out). :func:`globaldiff.report.write_report` is the
plain function behind it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="globaldiff-report",
        description=__doc__.split("\n\n")[0],
        epilog="Jobs with a .hydra/ folder but no results.json are listed as missing.",
    )
    parser.add_argument(
        "multirun_dir", type=Path, metavar="MULTIRUN_DIR",
        help="a Hydra multirun folder, e.g. outputs/multirun/2026-12-13_10-00-00",
    )  # fmt: skip
    parser.add_argument(
        "--split", choices=("test", "val"), default="test",
        help="the evaluation split to tabulate (default test; a job without it uses the other)",
    )  # fmt: skip
    parser.add_argument(
        "--out", type=Path, metavar="DIR", help="output folder (default: MULTIRUN_DIR)"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from ..report import METRICS, best_model_rows, build_report, format_cell

    console = Console()
    try:
        report = build_report(args.multirun_dir, args.split)
        paths = report.write(args.out)
    except (FileNotFoundError, ValueError) as error:
        console.print(f"[red]error:[/red] {escape(str(error))}", highlight=False)
        return 2
    table = Table(title=escape(report.title))
    table.add_column("method")
    for _, name, _ in METRICS:
        table.add_column(name, justify="right")
    table.add_column("seeds", justify="right")
    best = best_model_rows(report.rows)
    kinds = [row["kind"] for row in report.rows]
    for i, row in enumerate(report.rows):
        method = escape(row["method"])
        cells = [f"[italic]{method}[/italic]" if row["kind"] == "baseline" else method]
        for key, _, _ in METRICS:
            cell = format_cell(row.get(key))
            cells.append(f"[bold]{cell}[/bold]" if i in best[key] else cell)
        cells.append(str(row["seeds"]))
        # a rule between the baselines and the model rows
        table.add_row(*cells, end_section=kinds[i : i + 2] == ["baseline", "model"])
    console.print(table)
    for note in report.notes:
        console.print(f"note: {escape(note)}", highlight=False)
    console.print("wrote " + ", ".join(escape(str(p)) for p in paths.values()), highlight=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
