"""The angular and streaming benchmarks and the suite runner return their documented figures (tiny
sizes; no timing asserted)."""

from __future__ import annotations

import json
import math
import shlex

import pytest

from .test_entry_points import _benchmark

ANGULAR_PER_JOINTS = {
    "joints", "bones", "full_l1_ms", "matrix_mb", "bone_directions_ms", "full_l1_value",
    "frobenius_full_ms", "frobenius_gram_ms", "gram_speedup_over_full_l1",
    "gram_speedup_over_full_l2", "gram_rel_error", "full_l2_float32_rel_error",
    "sampled_pairs_per_frame", "sampled_l1_ms", "sampled_speedup_over_full_l1",
    "sampled_rel_error", "ratio_to_reference", "quadratic_ratio",
}  # fmt: skip
ANGULAR_POSITIVE = ANGULAR_PER_JOINTS - {"gram_rel_error", "full_l2_float32_rel_error"}
STREAMING_PER_DURATION = {
    "audio_seconds", "wall_seconds", "rtf", "seconds_per_audio_minute", "peak_rss_growth_mb",
}  # fmt: skip


def _positive(value: object) -> bool:
    return isinstance(value, int | float) and math.isfinite(value) and value > 0


def _check_angular(result: dict, joints: list[int]) -> None:
    assert set(result["per_joints"]) == {str(j) for j in joints}
    for figures in result["per_joints"].values():
        assert set(figures) >= ANGULAR_PER_JOINTS
        assert all(_positive(figures[key]) for key in ANGULAR_POSITIVE), figures
        # exact up to float32 rounding; the sampled estimate is near the full value
        assert figures["gram_rel_error"] < 1e-3 and figures["sampled_rel_error"] < 0.5
        assert isinstance(figures["gram_faster"], bool)
    step = result["training_step"]
    assert _positive(step["step_ms"]) and _positive(step["angular_55_ms"])
    assert isinstance(step["angular_dominates"], bool)


def test_angular_benchmark_runs(capsys):
    module = _benchmark("angular")
    args = ["--joints", "8", "16", "--batch", "1", "--frames", "60", "--repeats", "1"]
    result = module.main([*args, "--step-steps", "1"])
    _check_angular(result, [8, 16])
    assert result["reference_joints"] == 8
    assert result["per_joints"]["8"]["ratio_to_reference"] == 1
    assert "exact Frobenius variant via 3x3 Grams" in capsys.readouterr().out


def test_gram_form_equals_the_full_frobenius_distance():
    import torch

    module = _benchmark("angular")
    gen = torch.Generator().manual_seed(0)
    a, b = (torch.nn.functional.normalize(torch.randn(2, 3, 7, 3, generator=gen), dim=-1).double()
            for _ in range(2))  # fmt: skip
    torch.testing.assert_close(module.gram_l2(a, b), module.full_l2(a, b))


def test_streaming_benchmark_runs(capsys):
    module = _benchmark("streaming")
    result = module.main(
        ["--model", "small", "--durations", "1", "3", "--steps", "1", "--precision", "32"]
    )
    runs = result["precisions"]["32"]["durations"]
    assert set(runs) == {"1s", "3s"}
    for figures in runs.values():
        assert set(figures) >= STREAMING_PER_DURATION
        positive = STREAMING_PER_DURATION - {"peak_rss_growth_mb"}  # may be 0 when nothing grows
        assert all(_positive(figures[key]) for key in positive), figures
        assert figures["peak_rss_growth_mb"] >= 0
    assert runs["3s"]["audio_seconds"] == 3
    linearity = result["precisions"]["32"]["linearity"]
    assert _positive(linearity["rtf_ratio"]) and math.isfinite(linearity["memory_diff_mb"])
    assert result["goal"]["met"] is None  # the goal is judged at paper size only
    assert "goal: streaming" in capsys.readouterr().out


def test_run_all_writes_machine_and_figures(tmp_path, capsys):
    run_all = _benchmark("run_all")
    path = tmp_path / "r.json"
    run_all.main(["--quick", "--only", "angular", "--json", str(path)])
    assert path.is_file()
    saved = json.loads(path.read_text())
    machine = saved["machine"]
    assert {"cpu", "cpu_capability", "cpu_count", "torch", "torch_threads"} <= set(machine)
    assert machine["cpu"] and machine["cpu"] != "unknown CPU"
    assert machine["cpu_count"] >= 1 and machine["torch_threads"] >= 1
    assert list(saved["benchmarks"]) == ["angular"]
    _check_angular(saved["benchmarks"]["angular"], [55, 110, 220])
    assert saved["summary"] and all(row["benchmark"] == "angular" for row in saved["summary"])
    assert "GlobalDiff benchmarks" in capsys.readouterr().out


@pytest.mark.slow  # whole generation processes, ~25 s
def test_generate_cli_benchmark_times_whole_processes():
    result = _benchmark("generate_cli").main(
        ["--model", "small", "--seconds", "1", "2", "--precision", "32"]
    )
    walls = result["32"]["wall_seconds"]
    assert set(walls) == {1.0, 2.0} and all(_positive(w) for w in walls.values())
    assert math.isfinite(result["32"]["rtf"])


@pytest.mark.slow  # a cold numba compile, then two more librosa processes: about 1 min
def test_librosa_cache_race_benchmark_counts_crashes_per_mode(tmp_path, capsys):
    path = tmp_path / "race.json"
    args = ["--modes", "locked", "--trials", "1", "--processes", "2", "--warm", "1"]
    (locked,) = _benchmark("librosa_cache_race").main([*args, "--json", str(path)])
    assert locked["mode"] == "locked" and locked["processes_per_trial"] == 3
    assert locked["exit_codes"] == [{"cold": [0, 0], "warm": [0]}]
    assert locked["crashed_processes"] == locked["trials_with_a_crash"] == 0
    assert locked["trials_leaving_a_corrupt_cache"] == 0
    low, high = locked["trials_with_a_crash_ci95"]
    assert low == 0.0 and 0.9 < high <= 1.0  # one trial bounds the rate only loosely
    assert json.loads(path.read_text())["results"][0]["mode"] == "locked"
    assert "locked: a crash in 0/1 trials" in capsys.readouterr().out


def test_the_race_summary_tells_a_crash_from_a_corrupt_cache():
    module = _benchmark("librosa_cache_race")
    codes = [
        {"cold": [0, -11], "warm": [-11]},  # a corrupt cache: a process that only loads it dies
        {"cold": [-11, 0], "warm": [0]},  # a compiling process died; the cache left is whole
        {"cold": [0, 0], "warm": [0]},
    ]
    summary = module.summarise("plain", codes, [3.0, 1.0, 2.0])
    assert summary["crashed_processes"] == 3 and summary["processes_per_trial"] == 3
    assert summary["trials_with_a_crash"] == 2 and summary["trials_leaving_a_corrupt_cache"] == 1
    assert summary["trial_wall_s_median"] == 2.0
    low, high = summary["trials_leaving_a_corrupt_cache_ci95"]
    assert 0 < low < 1 / 3 < high < 1


def test_official_recipe_rows_from_run_directories(tmp_path):
    split = {
        "jitter": 3.0, "gt_jitter": 2.0, "diversity": 4.0, "gt_diversity": 5.0, "fgd": 40.0,
        "fgd_ci": [10.0, 70.0], "mean_pose_fgd": 400.0, "random_clip_fgd": 1.0,
        "beat_align": 0.7, "gt_beat_align": 0.75,
    }  # fmt: skip
    run = tmp_path / "run"
    run.mkdir()
    (run / "results.json").write_text(json.dumps({"splits": {"test": split}}))
    rows = _benchmark("official_recipe").main(
        ["runs", f"baseline={run}", "--out", str(tmp_path / "rows.csv")]
    )
    (row,) = rows
    assert row["row"] == "baseline" and row["jitter_ratio"] == 1.5
    assert row["diversity_ratio"] == 0.8 and row["fgd_vs_mean_pose"] == 0.1
    assert (tmp_path / "rows.csv").read_text().startswith("row,jitter_ratio")


def test_paper_flops_counts_a_real_training_step():
    """benchmarks/paper_flops.py counts the paper module's real training step: linear in the
    batch, backward about twice the forward, the generator the bulk and L_m's VAE inside."""
    bench = _benchmark("paper_flops")
    cfg, module = bench.build("paper_speaker2", audio_dim=64)
    one = bench.step_flops(module, cfg, 1, 64, [2])
    two = bench.step_flops(module, cfg, 2, 64, [2])
    assert two[0] == 2 * one[0] and two[1] == 2 * one[1]
    assert 1.5 < one[1] / one[0] < 2.5
    parts = one[2]
    assert parts["generator"] > 0.5 * one[0] and parts["  of which frozen VAE (L_m)"] > 0
    assert bench.steps_per_epoch(7569, 128, 1) == 59


@pytest.mark.slow  # four evaluation processes, about 2-4 min (the mechanism: test_evaluation.py)
def test_ablation_parts_rescores_a_sweep_with_part_evaluators(tiny_multirun, tmp_path, monkeypatch):
    """benchmarks/ablation_parts.py: every job's evaluated checkpoint scored again with the body
    and hand evaluators, the all-joint FGD equal to the job's own, and globaldiff-report giving
    the per-part columns over seeds."""
    from globaldiff.report import aggregate, collect_results

    bench = _benchmark("ablation_parts")
    monkeypatch.setenv("GLOBALDIFF_ROOT", str(tiny_multirun.parent))
    out = tmp_path / "parts"
    eval_overrides = ["pretrain.evaluator.max_steps=4", "data.synthetic.eval_minutes=1.0"]
    assert (
        bench.main([str(tiny_multirun), "--out", str(out), "--eval-overrides", *eval_overrides])
        == 0
    )
    jobs, _ = collect_results(tiny_multirun)
    rescored, missing = collect_results(out)
    assert len(rescored) == len(jobs) and not missing
    for job, again in zip(jobs, rescored, strict=True):
        assert again["splits"]["test"]["fgd"] == job["splits"]["test"]["fgd"]
        assert again["seed"] == job["seed"] and again["ablation_label"] == job["ablation_label"]
    rows = aggregate(rescored)
    model = next(r for r in rows if r["kind"] == "model")
    assert model["stats"]["fgd_hands"].n == 2 and model["stats"]["fgd_body"].mean >= 0
    # the final checkpoint instead of the evaluated one: another model, recorded as such
    last = tmp_path / "last"
    args = [str(tiny_multirun), "--out", str(last), "--checkpoint", "last"]
    assert bench.main([*args, "--eval-overrides", *eval_overrides]) == 0
    rescored_last, _ = collect_results(last)
    assert rescored_last[0]["checkpoint"].endswith("checkpoints/last.ckpt")
    # a rerun finds every job scored and evaluates nothing
    stamp = (out / jobs[0]["job_dir"].name / "results.json").stat().st_mtime_ns
    assert (
        bench.main([str(tiny_multirun), "--out", str(out), "--eval-overrides", *eval_overrides])
        == 0
    )
    assert (out / jobs[0]["job_dir"].name / "results.json").stat().st_mtime_ns == stamp


def test_ablation_curves_finds_each_seeds_lowest_validation_step(tmp_path, capsys):
    """benchmarks/ablation_curves.py: one curve per job from its metrics.csv, the row label and
    seed from its results.json, the lowest val/loss and its step printed, a CSV and a plot; two
    sweep folders are read together, global's listed first and local's row still first."""
    bench = _benchmark("ablation_curves")
    sweeps = [tmp_path / "sweep_global", tmp_path / "sweep_local"]
    for sweep, (representation, seed, lowest) in zip(
        sweeps, [("global", 1, 300), ("local", 0, 200)], strict=True
    ):
        folder = sweep / "0"
        folder.mkdir(parents=True)
        result = {"representation": representation, "seed": seed, "splits": {"test": {}}}
        (folder / "results.json").write_text(json.dumps(result))
        lines = ["epoch,step,train/loss,val/loss,val/loss_simple"]
        for step in range(100, 600, 100):
            lines.append(f"0,{step},2.0,,")  # a training row: no validation value
            lines.append(f"0,{step},,{1.0 + abs(step - lowest) / 1000},0.5")
        (folder / "metrics.csv").write_text("\n".join(lines) + "\n")
    out, plot = tmp_path / "curves.csv", tmp_path / "curves.png"
    assert bench.main([*map(str, sweeps), "--out", str(out), "--plot", str(plot)]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in printed[1:3]] == ["local", "global"]
    local = next(line.split() for line in printed if line.startswith("local"))
    assert local[1:4] == ["0", "1.0000", "200"] and local[-1] == "500"
    assert next(line for line in printed if line.startswith("global")).split()[3] == "300"
    rows = out.read_text().splitlines()
    assert rows[0] == "label,seed,step,key,value" and len(rows) == 1 + 2 * 5 * 2
    assert plot.stat().st_size > 10_000


@pytest.mark.slow
def test_training_compare_runs_both_commits_and_checks_their_step0_losses():
    """benchmarks/training.py --compare: a commit against itself agrees exactly at step 0 (about
    3 min: two real quickstart loops of a few steps, the corpus built once)."""
    training = _benchmark("training")
    result = training.compare("HEAD", steps=2, rounds=1, profile_steps=1)
    assert result["step0_max_relative_difference"] <= 1e-5
    assert _positive(result["speedup"])
    assert all(_positive(r["seconds_per_step"]) for rs in result["runs"].values() for r in rs)
    assert all(entry["self_ms_per_step"] >= 0 for p in result["profiles"].values() for entry in p)


def _side_by_side(script: str, python: str, scripts: object, *options: str) -> list[str]:
    """Run a benchmark against the official code at one round of one repeat on a batch of 2,
    1 thread; its stdout lines."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, str(root / "benchmarks" / script), "--reference-python", python,
         "--reference-scripts", str(scripts), "--threads", "1", "--rounds", "1",
         "--repeats", "1", "--batch", "2", *options],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout.splitlines()


def test_official_network_benchmark_runs_the_three_sides(tmp_path):
    """benchmarks/official_network.py with a stand-in for the reference's Scripts/ folder (the
    port under the reference's names: the real one runs outside the project), at a tiny size."""
    import sys

    scripts = tmp_path / "Scripts"
    (scripts / "FM").mkdir(parents=True)
    (scripts / "FM" / "Net.py").write_text(
        "from globaldiff.models.official import OfficialPartsNet\n"
        "class DiffusionDITNetPartsFixedExpressions2PostNorm(OfficialPartsNet):\n"
        "    def __init__(self, hidden_size=384, num_layers=6):\n"
        "        super().__init__(width=hidden_size, depth=num_layers)\n"
        "    def forward(self, x, t, **kw):\n"
        "        return super().forward(x, t, kw['hubert'], kw['pid'], kw['seed_poses'],\n"
        "                               expressions=kw['expressions'])\n"
    )
    (scripts / "SMPLXConfig.py").write_text(
        "import numpy as np\ndef GetBodyPartIndices(part, method):\n    return np.arange(6)\n"
    )
    lines = _side_by_side(
        "official_network.py", sys.executable, scripts, "--width", "128", "--depth", "1"
    )
    assert "width 128, depth 1" in lines[0] and "1 threads" in lines[0]
    for side in ("reference", "port", "project"):
        assert any(
            line.strip().startswith(f"{side}:") and "x the reference" in line for line in lines
        )


def test_official_step_benchmark_runs_the_projects_side(tmp_path):
    """benchmarks/official_step.py's project side with the authors' model at paper size, from
    stand-ins for their released files, on a batch of 2 (the reference side needs the official
    repository, which runs outside the project; the paper side is the same code path)."""
    lines = _side_by_side("official_step.py", "unused", tmp_path, "--sides", "official")
    assert "paper size, batch 2 x 60 frames" in lines[0] and "1 threads" in lines[0]
    assert any(line.strip().startswith("official:") and "(median of 1)" in line for line in lines)


def test_the_complete_ablation_runs_its_lanes_and_scores_every_row(tmp_path, monkeypatch, capsys):
    """benchmarks/ablation_complete.py --dry-run: the lanes' sweeps, and for finished sweeps the
    scoring commands with every checkpoint under its row's label, rows in the paper's order."""
    complete = _benchmark("ablation_complete")
    monkeypatch.setenv("GLOBALDIFF_ROOT", str(tmp_path))
    multirun = tmp_path / "outputs" / "multirun"
    (tmp_path / "data" / "cache" / "synthetic" / "v2_corpus").mkdir(parents=True)
    full = "global + L_j + L_s + L_m"
    labels = {"ablation31_a": (["global + L_j", "global + L_j + L_s"], [0, 1, 2]),
              "ablation31_full": ([full], [0, 1, 2]),
              "ablation31_official": (["authors network + L_j + L_s + L_m"], [0, 1, 2]),
              "ablation31_b": (["local", "global"], [0, 1, 2])}  # fmt: skip
    for sweep, (rows, seeds) in labels.items():
        for job, (label, seed) in enumerate((r, s) for r in rows for s in seeds):
            folder = multirun / sweep / str(job)
            (folder / ".hydra").mkdir(parents=True)
            result = {"ablation_label": label, "seed": seed, "splits": {"test": {"fgd": 1.0}}}
            (folder / "results.json").write_text(json.dumps(result))

    complete.main(["train", "b", "--dry-run"])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and all(line.startswith("$ globaldiff-train -m") for line in lines)
    assert "model=official_small" in lines[0] and "ablation31_official" in lines[0]
    assert "ckpt_path=last" in lines[1] and "+ablation=local,global seed=0,1,2" in lines[1]
    complete.main(["train", "a", "--dry-run"])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and "+ablation=global_lj_ls_lm seed=0,1,2" in lines[1]

    complete.main(["score", "--out", str(tmp_path / "out"), "--dry-run"])
    lines = capsys.readouterr().out.splitlines()
    depth = next(line for line in lines if "model-error-depth" in line)
    order = ["local", "global", "global + L_j", "global + L_j + L_s", "global + L_j + L_s + L_m",
             "authors network + L_j + L_s + L_m"]  # fmt: skip
    words = shlex.split(depth.removeprefix("$ "))
    found = [words[i + 1].split("=")[0] for i, w in enumerate(words) if w == "--checkpoint"]
    assert found == [label for label in order for _ in range(3)]
    generated = [line for line in lines if line.startswith("$ globaldiff-generate")]
    assert len(generated) == 18  # every job, for Figure 6 and its accelerations
    figure, accelerations = (
        shlex.split(line.removeprefix("$ ")) for line in lines if "fingertip-trajectory" in line
    )
    drawn = [figure[i + 1].split("=")[0] for i, w in enumerate(figure) if w == "--motion"]
    assert drawn == ["ground truth", *order] and "--out" in figure  # seed 0 of each row
    listed = [accelerations[i + 1] for i, w in enumerate(accelerations) if w == "--motion"]
    assert len(listed) == 19 and "--csv" in accelerations and "--out" not in accelerations
    assert listed[3].startswith(f"local seed 2={tmp_path / 'out' / 'fig6' / 'local_seed2'}")
    assert sum("ablation_parts.py" in line for line in lines) == 4
    assert sum("ablation_curves.py" in line for line in lines) == 1  # all rows in one figure
    assert any(line.startswith("$ globaldiff-report") for line in lines)

    (multirun / "ablation31_b" / "5" / "results.json").unlink()  # a job not finished
    with pytest.raises(SystemExit, match="unfinished jobs"):
        complete.main(["score", "--out", str(tmp_path / "out"), "--dry-run"])
