"""The installed commands and the benchmark scripts start and run (tiny sizes; no timing asserted)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]


def _benchmark(name: str):
    """A script of benchmarks/ as a module (they are scripts, not a package)."""
    spec = importlib.util.spec_from_file_location(
        f"bench_{name}", PROJECT_ROOT / "benchmarks" / f"{name}.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_analyze_help_runs_as_a_module():
    out = subprocess.run(
        [sys.executable, "-m", "globaldiff.cli.analyze", "error-accumulation", "--help"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert "--rest-joints" in out.stdout


def test_kinematics_benchmark_runs(capsys):
    module = _benchmark("kinematics")
    result = module.main(["--windows", "2", "--frames", "3", "--repeats", "1"])
    assert result["per_window_rest_joints"]["loop_over_global"] > 0
    assert "goal: global form" in capsys.readouterr().out


def test_data_benchmark_runs(capsys):
    module = _benchmark("data")
    result = module.main(
        [
            "--minutes",
            "1.5",
            "--speakers",
            "2",
            "--batch-size",
            "4",
            "--batches",
            "2",
            "--steps",
            "1",
            "--workers",
            "0",
        ]
    )
    assert (
        result["preprocess_minutes_per_second"] > 0 and result["train_step_windows_per_second"] > 0
    )
    assert "goal: loader" in capsys.readouterr().out


def test_training_benchmark_runs(capsys):
    module = _benchmark("training")
    result = module.main(
        [
            "--sizes",
            "small",
            "--batch-size",
            "2",
            "--steps",
            "1",
            "--seconds",
            "2",
            "--precisions",
            "32",
        ]
    )
    assert (
        result["training_step_ms"]["small"]["simple"] > 0 and result["generation_rtf"]["32_2s"] > 0
    )
    assert "goal: generation" in capsys.readouterr().out


def test_evaluation_benchmark_runs(capsys):
    module = _benchmark("evaluation")
    result = module.main(["--minutes", "3", "--eval-minutes", "1", "--steps", "1"])
    assert result["interval_seconds"] > 0
    assert result["evaluation_seconds"] > 0 and result["fgd_state_bytes_per_metric"] > 0
    assert "FGD state" in capsys.readouterr().out


def _one_line_error(args: list[str], tmp_path) -> str:
    done = subprocess.run(
        [sys.executable, "-m", *args, f"hydra.run.dir={tmp_path / 'run'}"],
        capture_output=True, text=True, cwd=tmp_path, timeout=300,
    )  # fmt: skip
    assert done.returncode == 2, done.stdout[-2000:] + done.stderr[-2000:]
    errors = [line for line in (done.stdout + done.stderr).splitlines() if "ERROR" in line]
    assert len(errors) == 1, done.stdout + done.stderr
    assert "Traceback" not in done.stderr
    return errors[0]


def test_eval_without_arguments_names_the_missing_key(tmp_path):
    line = _one_line_error(["globaldiff.cli.eval"], tmp_path)
    assert "give ckpt_path= or pred_dir=" in line and "globaldiff-eval ckpt_path=" in line


def test_generate_without_speech_names_the_missing_key(tmp_path):
    line = _one_line_error(["globaldiff.cli.generate", "ckpt_path=x.ckpt", "speaker=2"], tmp_path)
    assert "missing audio=" in line and "globaldiff-generate ckpt_path=" in line


def test_interval_calibration_benchmark_runs(capsys):
    module = _benchmark("intervals")
    result = module.main(["--sets", "3", "--blocks", "6", "--fgd-sets", "2"])
    assert set(result["ratio"][6]) == {"jackknife", "bca", "percentile"}
    assert "jackknife" in result["fgd"][24]
    assert "coverage of the target" in capsys.readouterr().out
