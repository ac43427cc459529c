"""Run every benchmark in this folder, print one summary table, and write all figures as JSON.

    python benchmarks/run_all.py [--quick] [--only NAME ...] [--device cpu|cuda]
                                 [--json benchmarks/results.json]

Each benchmark script runs in this process through its ``main(argv)``, whose returned dict is kept
whole under ``benchmarks.<name>`` in the JSON, next to the machine it ran on. The table picks each
benchmark's headline figures and the goal the issue set for it. ``--quick`` passes the smallest
sizes and repeats to every script (the whole suite in a couple of minutes; its figures are for
checking that the suite runs, not for reporting). ``--device cuda`` runs the benchmarks that
can use a GPU there (kinematics, training, angular, streaming), with bfloat16 sampling as well;
the data pipeline and the evaluation always run on the CPU, as they do in training.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import math
import platform
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import torch
from rich.console import Console
from rich.table import Table

from globaldiff.utils.io import atomic_output
from globaldiff.utils.machine import describe_machine, machine_info

BENCH_DIR = Path(__file__).resolve().parent
NAMES = ("kinematics", "training", "data", "angular", "streaming", "evaluation", "generate_cli")
# Benchmarks with a device of their own; the others (data, evaluation) run on the CPU.
ON_DEVICE = {"kinematics", "training", "angular", "streaming"}

Row = tuple[str, str, str, bool | None]  # figure, value, goal, met (None: no goal)


# ---------------------------------------------------------------------- arguments per benchmark
def benchmark_args(name: str, quick: bool, device: str) -> list[str]:
    """The argv each script's ``main`` gets: its defaults, or its smallest sizes with ``quick``."""
    cuda = device == "cuda"
    precisions = ["32", "bf16"] if cuda or not quick else ["32"]
    if name == "kinematics":
        sizes = ["--windows", "8", "--frames", "60", "--repeats", "3"] if quick else []
        return [*sizes, "--device", device]
    if name == "training":  # no --device flag: its module-level DEVICE is set in _configure
        if quick:
            return [
                "--sizes",
                "small",
                "--batch-size",
                "4",
                "--steps",
                "2",
                "--seconds",
                "4",
                "--precisions",
                *precisions,
            ]
        return ["--precisions", *precisions]
    if name == "data":
        if quick:
            return [
                "--minutes",
                "1.5",
                "--speakers",
                "2",
                "--batch-size",
                "16",
                "--batches",
                "5",
                "--steps",
                "2",
                "--workers",
                "0",
            ]
        return []
    if name == "angular":
        sizes = ["--batch", "2", "--repeats", "2", "--step-steps", "1"] if quick else []
        return [*sizes, "--device", device]
    if name == "streaming":
        sizes = ["--model", "small", "--durations", "10", "60"] if quick else []
        return [*sizes, "--precision", *precisions, "--device", device]
    if name == "evaluation":
        return ["--minutes", "3", "--eval-minutes", "1", "--steps", "1"] if quick else []
    if name == "generate_cli":  # whole globaldiff-generate processes; start-up cancels out
        if quick:
            return ["--model", "small", "--seconds", "1", "2", "--precision", "32"]
        return ["--seconds", "10", "130", "--precision", "auto", "32"]
    raise ValueError(f"unknown benchmark {name!r}")


def load(name: str) -> ModuleType:
    """The script ``benchmarks/<name>.py`` as a module, by its plain name when that resolves to it
    (the scripts import each other by plain name, e.g. ``from training import ...``), else by
    path under a private name (another module of that name was imported first)."""
    if str(BENCH_DIR) not in sys.path:
        sys.path.insert(0, str(BENCH_DIR))
    path = BENCH_DIR / f"{name}.py"
    try:
        module = importlib.import_module(name)
        if Path(module.__file__ or "").resolve() == path:
            return module
    except ImportError:
        pass
    spec = importlib.util.spec_from_file_location(f"_benchmark_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _configure(device: str) -> None:
    """training.py has no --device flag; it reads its module-level DEVICE at call time (also when
    angular.py and streaming.py call its helpers)."""
    for module in (load("training"), sys.modules.get("training")):
        if module is not None:
            module.DEVICE = torch.device(device)


def machine(device: str) -> dict:
    """globaldiff.utils.machine's record (CPU model, threads, vector unit) plus the platform."""
    return {**machine_info(), "platform": platform.platform(), "device": device}


# ---------------------------------------------------------------------- headline figures
def _num(value: object, fmt: str = ".3g", unit: str = "") -> str:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return str(value)
    return f"{value:{fmt}}{unit}"


def _kinematics(f: dict) -> list[Row]:
    rows = []
    for case, label in (("per_window_rest_joints", "per-window"), ("shared_rest_joints", "shared")):
        ratio = f[case]["loop_over_global"]
        rows.append(
            (
                f"loop / global ({label} rest joints)",
                _num(ratio, ".2f", "x"),
                ">= 5x" if case == "per_window_rest_joints" else "(goal is per-window)",
                ratio >= 5 if case == "per_window_rest_joints" else None,
            )
        )
        rows.append(
            (
                f"chained FK / global ({label})",
                _num(f[case]["local_over_global"], ".2f", "x"),
                "",
                None,
            )
        )
    return rows


def _training(f: dict) -> list[Row]:
    rows = []
    for size, step in f["training_step_ms"].items():
        rows.append((f"step {size}, L_simple", _num(step["simple"], ".1f", " ms"), "", None))
        rows.append(
            (f"step {size}, all constraints", _num(step["all_constraints"], ".1f", " ms"), "", None)
        )
        paper = size == "paper"  # the goal is set at paper size
        rows.append(
            (
                f"constraint overhead {size}",
                f"{100 * step['overhead']:+.0f}%",
                "<= +25%" if paper else "(paper size)",
                step["overhead"] <= 0.25 if paper else None,
            )
        )
    for key, rtf in f["generation_rtf"].items():
        rows.append((f"generation RTF paper {key}", _num(rtf, ".3f"), "<= 0.2", rtf <= 0.2))
    return rows


def _data(f: dict) -> list[Row]:
    rows = [
        ("preprocessing", _num(f["preprocess_minutes_per_second"], ".2f", " rec-min/s"), "", None)
    ]
    for workers, ratio in f["loader_over_step"].items():
        rows.append(
            (f"loader / step, {workers} workers", _num(ratio, ".1f", "x"), ">= 10x", ratio >= 10)
        )
    return rows


def _angular(f: dict) -> list[Row]:
    ref = f["reference_joints"]
    rows = []
    for joints, g in f["per_joints"].items():
        rows.append((f"full L1 J={joints}", _num(g["full_l1_ms"], ".2f", " ms"), "", None))
        if int(joints) != ref:
            rows.append(
                (
                    f"time ratio J={joints} / J={ref}",
                    _num(g["ratio_to_reference"], ".2f", "x"),
                    f"(quadratic {g['quadratic_ratio']:.2f}x)",
                    None,
                )
            )
        rows.append(
            (
                f"Gram L2 speed-up J={joints}",
                _num(g["gram_speedup_over_full_l1"], ".2f", "x"),
                "> 1x (faster)",
                g["gram_faster"],
            )
        )
        rows.append(
            (
                f"sampled L1 speed-up J={joints}",
                _num(g["sampled_speedup_over_full_l1"], ".2f", "x"),
                f"rel. error {100 * g['sampled_rel_error']:.2f}%",
                g["sampled_faster"],
            )
        )
    step = f["training_step"]
    rows.append(
        (
            "angular J=55 share of small step",
            f"{100 * step['angular_share_of_step']:.1f}%",
            "(dominates if > 50%)",
            None,
        )
    )
    return rows


def _streaming(f: dict) -> list[Row]:
    paper = f["model"] == "paper"
    rows = []
    for precision, v in f["precisions"].items():
        for key, run in v["durations"].items():
            rows.append(
                (
                    f"RTF {f['model']} {precision} {key}",
                    _num(run["rtf"], ".3f"),
                    "<= 0.2" if paper else "(paper size)",
                    run["rtf"] <= 0.2 if paper else None,
                )
            )
        lin = v["linearity"]
        if lin["rtf_ratio"] is not None:
            rows.append(
                (
                    f"RTF {lin['rtf_ratio_of']} {precision}",
                    _num(lin["rtf_ratio"], ".2f", "x"),
                    "~1x (linear)",
                    None,
                )
            )
            rows.append(
                (
                    f"peak RSS {lin['memory_diff_of']} {precision}",
                    _num(lin["memory_diff_mb"], "+.1f", " MB"),
                    "",
                    None,
                )
            )
    return rows


def _evaluation(f: dict) -> list[Row]:
    share = f["evaluation_seconds"] / 5 / f["training_epoch_seconds"]
    return [
        (
            f"one validation split ({f['val_seconds']:.0f} s audio)",
            _num(f["evaluation_seconds"], ".2f", " s"),
            "",
            None,
        ),
        ("95% intervals of every metric", _num(f.get("interval_seconds"), ".2f", " s"), "", None),
        ("training epoch", _num(f["training_epoch_seconds"], ".2f", " s"), "", None),
        ("evaluation per epoch (every 5)", f"{100 * share:.0f}% of an epoch", "", None),
    ]


def _generate_cli(f: dict) -> list[Row]:
    paper = f["model"] == "paper"
    short, long = f["seconds"]
    rows = []
    for precision, run in f.items():
        if not isinstance(run, dict) or "rtf" not in run:
            continue
        rows.append(
            (
                f"globaldiff-generate RTF {f['model']} precision={precision} "
                f"({long:g} s - {short:g} s of speech)",
                _num(run["rtf"], ".3f"),
                "<= 0.2" if paper else "(paper size)",
                run["rtf"] <= 0.2 if paper else None,
            )
        )
    return rows


HEADLINES: dict[str, Callable[[dict], list[Row]]] = {
    "kinematics": _kinematics,
    "training": _training,
    "data": _data,
    "angular": _angular,
    "streaming": _streaming,
    "evaluation": _evaluation,
    "generate_cli": _generate_cli,
}


def summary_rows(results: dict[str, dict]) -> list[tuple[str, str, str, str, bool | None]]:
    """``(benchmark, figure, value, goal, met)`` rows; a failed benchmark or one whose figures
    lack a key gets one row saying so instead of failing the whole summary."""
    rows = []
    for name, figures in results.items():
        if "error" in figures:
            rows.append((name, "FAILED", figures["error"].splitlines()[-1], "", False))
            continue
        try:
            rows.extend((name, *row) for row in HEADLINES[name](figures))
        except (KeyError, TypeError, ZeroDivisionError) as error:
            rows.append((name, "figures unreadable", repr(error), "", None))
    return rows


def print_table(rows: list, title: str) -> None:
    table = Table(title=title)
    for column in ("benchmark", "figure", "value", "goal", "met?"):
        table.add_column(column, justify="right" if column == "value" else "left")
    verdicts = {True: "[green]yes[/green]", False: "[red]NO[/red]", None: "-"}
    for name, figure, value, goal, met in rows:
        table.add_row(name, figure, value, goal, verdicts[met])
    Console(width=max(120, Console().width)).print(table)


# ---------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="smallest sizes and repeats")
    parser.add_argument("--only", nargs="+", choices=NAMES, help="run only these benchmarks")
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    parser.add_argument("--json", default=str(BENCH_DIR / "results.json"), help="output file")
    args = parser.parse_args(argv)
    if args.device == "cuda" and not torch.cuda.is_available():
        parser.error("--device cuda: no CUDA device available")

    names = [name for name in NAMES if args.only is None or name in args.only]
    _configure(args.device)
    results: dict[str, dict] = {}
    timings: dict[str, float] = {}
    for name in names:
        argv_ = benchmark_args(name, args.quick, args.device)
        print(f"\n=== {name}: {' '.join(argv_)}", flush=True)
        start = time.perf_counter()
        try:
            results[name] = load(name).main(argv_)
        except Exception:  # one broken benchmark should not lose the others' figures
            traceback.print_exc()
            results[name] = {"error": traceback.format_exc()}
        timings[name] = time.perf_counter() - start

    rows = summary_rows(results)
    output = {
        "machine": machine(args.device),
        "quick": args.quick,
        "device": args.device,
        "benchmark_devices": {n: args.device if n in ON_DEVICE else "cpu" for n in names},
        "arguments": {name: benchmark_args(name, args.quick, args.device) for name in names},
        "wall_seconds": timings,
        "benchmarks": results,
        "summary": [
            dict(zip(("benchmark", "figure", "value", "goal", "met"), row, strict=True))
            for row in rows
        ],
    }
    print()
    mode = "quick (smoke sizes, not real figures)" if args.quick else "full"
    print_table(rows, f"GlobalDiff benchmarks, {mode}, {args.device}, on {describe_machine()}")
    with atomic_output(args.json) as tmp:
        tmp.write_text(json.dumps(output, indent=2, default=str))
    print(f"figures written to {args.json}")
    return output


if __name__ == "__main__":
    sys.exit(1 if any("error" in f for f in main()["benchmarks"].values()) else 0)
