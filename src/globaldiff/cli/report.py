"""``globaldiff-report``: the paper's ablation table from a multirun of ``globaldiff-train`` jobs.

    globaldiff-report MULTIRUN_DIR [--split test|val] [--out DIR]

Reads every ``<job>/results.json`` below MULTIRUN_DIR, groups the jobs by configuration (ignoring
the seed), prints the table (mean ± 95% interval over seeds, the best row in bold, † / ≈ where a
difference from the row above / the best row is not significant; the legend says exactly how) and
prints each ablation step's change from the row above (the difference of the means with its 95% Welch
interval and p), and writes ``ablation.md``, ``ablation.csv``, ``ablation.png`` and
``ablation_steps.csv`` to MULTIRUN_DIR (or --out).
:func:`globaldiff.report.write_report` is the plain function behind it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..utils.console import quiet_third_party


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
    quiet_third_party()
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from ..report import (
        STEPS_LEGEND,
        STEPS_TITLE,
        build_report,
        format_difference,
        step_effects,
        table_cells,
        table_metrics,
    )

    console = Console()
    try:
        report = build_report(args.multirun_dir, args.split)
        paths = report.write(args.out)
    except (FileNotFoundError, ValueError) as error:
        console.print(f"[red]error:[/red] {escape(str(error))}", highlight=False)
        return 2
    table = Table(title=escape(report.title))
    table.add_column("method")
    metrics, cells = table_cells(report.rows)
    for _, name, _ in metrics:
        table.add_column(name, justify="right")
    table.add_column("seeds", justify="right")
    kinds = [row["kind"] for row in report.rows]
    for i, (row, row_cells) in enumerate(zip(report.rows, cells, strict=True)):
        method = escape(row["method"])
        line = [f"[italic]{method}[/italic]" if row["kind"] == "baseline" else method]
        for text, bold, marks in row_cells:
            text = f"[bold]{escape(text)}[/bold]" if bold else escape(text)
            line.append(f"{text} {marks}" if marks else text)
        line.append(str(row["seeds"]))
        # a rule between the baselines and the model rows
        table.add_row(*line, end_section=kinds[i : i + 2] == ["baseline", "model"])
    console.print(table)
    for line in report.legend:
        console.print(f"legend: {escape(line)}", highlight=False)
    for note in report.notes:
        console.print(f"note: {escape(note)}", highlight=False)
    steps = step_effects(report.rows)
    if steps:
        table = Table(title=STEPS_TITLE)
        table.add_column("step")
        keys = [key for key, _, _ in table_metrics(report.rows)]
        for name in (name for _, name, _ in table_metrics(report.rows)):
            table.add_column(name, justify="right")
        for step in steps:
            cells = [format_difference(step["differences"][key]) for key in keys]
            table.add_row(escape(f"{step['method']} vs {step['previous']}"), *map(escape, cells))
        console.print(table)
        console.print(f"legend: {escape(STEPS_LEGEND)}", highlight=False)
    console.print("wrote " + ", ".join(escape(str(p)) for p in paths.values()), highlight=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
