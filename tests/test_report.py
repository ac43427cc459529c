"""``globaldiff-report``: fake multiruns of results.json files aggregate into the ablation table."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from globaldiff.cli.report import main
from globaldiff.report import (
    PAPER_ROWS,
    aggregate,
    build_report,
    collect_results,
    compare_stats,
    derive_label,
    difference,
    format_difference,
    format_markdown,
    holm_adjust,
    plot_caption,
    step_effects,
    summarize,
    write_report,
)

# The five paper rows as the ablation configs name them, in a scrambled job order.
ROWS = {
    "local": ("local", {"anchor": 0.0, "angular": 0.0, "latent": 0.0}),
    "global": ("global", {"anchor": 0.0, "angular": 0.0, "latent": 0.0}),
    "global_lj": ("global", {"anchor": 1.0, "angular": 0.0, "latent": 0.0}),
    "global_lj_ls": ("global", {"anchor": 1.0, "angular": 1.0, "latent": 0.0}),
    "global_lj_ls_lm": ("global", {"anchor": 1.0, "angular": 1.0, "latent": 0.2}),
}
LABELS = dict(zip(ROWS, PAPER_ROWS, strict=True))
JOB_ORDER = ["global_lj_ls", "local", "global_lj_ls_lm", "global", "global_lj"]
SEEDS = (0, 1)


def model_metrics(name: str, seed: int, split: str = "test") -> dict[str, float]:
    """Known metrics: the full model has the best FGD and BeatAlign, local the best Diversity,
    global + L_j the best MSE; val is offset from test."""
    r = list(ROWS).index(name)
    offset = 0.5 if split == "val" else 0.0
    return {
        "fgd": 2.0 - 0.3 * r + 0.1 * seed + offset,
        "beat_align": 0.5 + 0.02 * r + 0.01 * seed + offset,
        "diversity": 10.0 - r + 0.25 * seed,
        "face_mse": abs(r - 2) + 0.1 + 0.05 * seed,
    }


def split_metrics(model: dict[str, float], seed: int) -> dict[str, float]:
    return {
        **model, "face_lvd": 0.1,
        "gt_fgd": 0.2, "gt_beat_align": 0.63 + 0.01 * seed, "gt_diversity": 9.0,
        "random_clip_fgd": 3.0 + seed, "random_clip_beat_align": 0.5, "random_clip_diversity": 9.1,
        "mean_pose_fgd": 5.0, "mean_pose_beat_align": 0.0, "mean_pose_diversity": 0.0,
        "num_sequences": 4, "num_frames": 1600,
    }  # fmt: skip


def write_job(job_dir: Path, **results) -> Path:
    (job_dir / ".hydra").mkdir(parents=True, exist_ok=True)
    (job_dir / ".hydra" / "overrides.yaml").write_text("- seed=0\n")
    path = job_dir / "results.json"
    path.write_text(json.dumps(results))
    return path


def paper_job(job_dir: Path, name: str, seed: int, splits=("test", "val")) -> Path:
    representation, loss = ROWS[name]
    return write_job(
        job_dir,
        task="generator", ablation=name, ablation_label=LABELS[name],
        representation=representation,
        loss={"simple": 1.0, "position": 1.0, **loss, "seed": 0.1}, seed=seed,
        overrides=[f"+ablation={name}", f"seed={seed}"], run_dir=str(job_dir), checkpoint="x.ckpt",
        splits={s: split_metrics(model_metrics(name, seed, s), seed) for s in splits},
    )  # fmt: skip


@pytest.fixture
def multirun(tmp_path) -> Path:
    """5 ablation rows x 2 seeds, jobs 0..9 (job 9 nested one level deeper)."""
    root = tmp_path / "multirun" / "2026-12-13_10-00-00"
    jobs = [(name, seed) for seed in SEEDS for name in JOB_ORDER]
    for i, (name, seed) in enumerate(jobs):
        paper_job(root / ("sweep/9" if i == 9 else str(i)), name, seed)
    (root / "multirun.yaml").write_text("hydra: {}\n")
    return root


def expected(name: str, key: str, split: str = "test") -> tuple[float, float]:
    values = np.array([model_metrics(name, s, split)[key] for s in SEEDS])
    return values.mean(), values.std(ddof=1)


# Student t quantiles t_{0.975, dof} from a table, to check the half-widths by hand.
T975 = {1: 12.706204736174698, 2: 4.302652729749464, 3: 3.182446305284263}


def half_width(values) -> float:
    """The 95% t half-width of the mean, by hand: t_{0.975, n-1} * s / sqrt(n)."""
    n = len(values)
    mean = sum(values) / n
    s = (sum((v - mean) ** 2 for v in values) / (n - 1)) ** 0.5
    return T975[n - 1] * s / n**0.5


def table_lines(markdown: str) -> list[list[str]]:
    """The cells of the report's first table (the ablation table, not the steps below it)."""
    lines = markdown.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| "))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("| ")), len(lines))
    rows = [line for line in lines[start:end] if "---" not in line]
    return [[c.strip() for c in line.strip("|").split("|")] for line in rows]


def test_rows_in_paper_order_with_exact_means_and_stds(multirun):
    results, missing = collect_results(multirun)
    assert len(results) == 10 and missing == []
    assert all(r["job_dir"] == Path(r["run_dir"]) for r in results)
    rows = aggregate(results)
    assert [r["method"] for r in rows] == [
        "ground truth", "random clip", "mean pose", *PAPER_ROWS,
    ]  # fmt: skip
    assert [r["kind"] for r in rows] == ["baseline"] * 3 + ["model"] * 5
    for row in rows[3:]:
        name = next(n for n, label in LABELS.items() if label == row["method"])
        assert row["seeds"] == 2 and row["split"] == "test"
        assert sorted(row["seed_values"]) == [0, 1]
        for key in ("fgd", "beat_align", "diversity", "face_mse"):
            np.testing.assert_allclose(row[key], expected(name, key), rtol=1e-12)
    gt, clip, pose = rows[:3]
    assert gt["seeds"] == 10 and gt["face_mse"] is None
    np.testing.assert_allclose(gt["beat_align"][0], np.mean([0.63, 0.64]))
    np.testing.assert_allclose(gt["diversity"], (9.0, 0.0))
    np.testing.assert_allclose(gt["fgd"], (0.2, 0.0))
    np.testing.assert_allclose(clip["fgd"], (3.5, np.std([3.0] * 5 + [4.0] * 5, ddof=1)))
    assert clip["face_mse"] is None and pose["diversity"] == (0.0, 0.0)


def test_markdown_table_bold_best_and_notes(multirun):
    markdown = build_report(multirun).markdown()
    lines = markdown.splitlines()
    assert lines[0] == f"# Ablation on the test split: {multirun}"
    table = table_lines(markdown)
    assert table[0] == ["method", "FGD ↓", "BeatAlign ↑", "Diversity ↑", "MSE ↓", "seeds"]
    body = {cells[0]: cells[1:] for cells in table[1:]}
    assert list(body) == ["*ground truth*", "*random clip*", "*mean pose*", *PAPER_ROWS]
    assert body["*ground truth*"][3] == "-" and body["*ground truth*"][0] == "0.2000 ± 0.0000"
    mean, _ = expected("global", "fgd")
    h = half_width([model_metrics("global", seed)["fgd"] for seed in SEEDS])
    # mean ± 95% t half-width; † as Welch's p against local (the row above) is 0.051 >= 0.05
    assert body["global"][0] == f"{mean:.4f} ± {h:.4f} †"
    assert body["global"][4] == "2"
    bold = {
        column: [label for label, cells in body.items() if cells[i].startswith("**")]
        for i, column in enumerate(["fgd", "beat_align", "diversity", "face_mse"])
    }
    assert bold == {
        "fgd": ["global + L_j + L_s + L_m"],
        "beat_align": ["global + L_j + L_s + L_m"],
        "diversity": ["local"],
        "face_mse": ["global + L_j"],
    }
    assert "gt_fgd" in markdown and "ddof=1" in markdown
    assert "seeds per model row: 2 (every row)." in markdown
    assert "Welch's t-test" in markdown and "p >= 0.05" in markdown


def test_write_report_csv_and_png(multirun):
    paths = write_report(multirun)
    assert set(paths) == {"markdown", "csv", "png", "steps_csv"}
    assert all(p.parent == multirun and p.is_file() for p in paths.values())
    assert not list(multirun.glob(".*.tmp*"))  # atomic writes left no temporary files
    with paths["csv"].open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    per_metric = [
        "mean", "std", "n", "half_width", "lo", "hi", "interval", "boot_half_width",
        "p_prev", "sig_prev", "p_best", "sig_best",
    ]  # fmt: skip
    assert list(rows[0]) == ["method", "split", "seeds"] + [
        f"{key}_{stat}"
        for key in ("fgd", "beat_align", "diversity", "face_mse")
        for stat in per_metric
    ]  # no jitter columns: these results.json files predate the jitter metrics
    assert [r["method"] for r in rows] == ["ground truth", "random clip", "mean pose", *PAPER_ROWS]
    assert rows[0]["face_mse_mean"] == "" and rows[0]["face_mse_std"] == ""
    for row in rows[3:]:
        name = next(n for n, label in LABELS.items() if label == row["method"])
        assert row["split"] == "test" and row["seeds"] == "2"
        for key in ("fgd", "beat_align", "diversity", "face_mse"):
            np.testing.assert_allclose(
                (float(row[f"{key}_mean"]), float(row[f"{key}_std"])), expected(name, key)
            )
            h = half_width([model_metrics(name, seed)[key] for seed in SEEDS])
            np.testing.assert_allclose(float(row[f"{key}_half_width"]), h, rtol=1e-9)
            assert row[f"{key}_n"] == "2" and row[f"{key}_interval"] == "t"
            assert row[f"{key}_boot_half_width"] == ""  # old files: no bootstrap intervals
    png = paths["png"].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_missing_job_and_split_fallback_are_noted(multirun):
    (multirun / "10" / ".hydra").mkdir(parents=True)
    (multirun / "10" / ".hydra" / "overrides.yaml").write_text("- seed=2\n")
    paper_job(multirun / "11", "global", 2, splits=("val",))
    # an evaluation run inside a finished job (benchmarks/ablation_parts.py) is part of that job
    (multirun / "11" / "eval" / ".hydra").mkdir(parents=True)
    report = build_report(multirun)
    assert report.missing == [multirun / "10"]
    markdown = report.markdown()
    assert "1 job(s) without results.json" in markdown and "`10/`" in markdown
    assert "global: no test split in `11/`; their val metrics are used." in markdown
    row = next(r for r in report.rows if r["method"] == "global")
    assert row["seeds"] == 3 and row["split"] == "test+val"
    values = [model_metrics("global", s)["fgd"] for s in SEEDS] + [
        model_metrics("global", 2, "val")["fgd"]
    ]
    np.testing.assert_allclose(row["fgd"], (np.mean(values), np.std(values, ddof=1)))


def test_derived_labels_without_ablation_label(tmp_path):
    base = {"simple": 1.0, "position": 1.0, "anchor": 0.0, "angular": 0.0, "latent": 0.0}
    metrics = split_metrics(model_metrics("global", 0), 0)
    jobs = [
        ("local", base),
        ("global", {**base, "anchor": 1.0}),
        ("global", {**base, "anchor": 1.0, "angular": 1.0, "latent": 0.2}),
        ("global", {**base, "position": 0.0, "anchor": 1.0}),
    ]
    for i, (representation, loss) in enumerate(jobs):
        for seed in SEEDS:
            write_job(
                tmp_path / f"{i}_{seed}", representation=representation, loss=loss, seed=seed,
                splits={"test": metrics},
            )  # fmt: skip
    write_job(tmp_path / "bare", splits={"test": metrics})  # nothing but splits
    rows = aggregate(collect_results(tmp_path)[0])
    models = [r for r in rows if r["kind"] == "model"]
    assert [(r["method"], r["seeds"]) for r in models] == [
        ("local", 2), ("global + L_j", 2), ("global + L_j + L_s + L_m", 2),
        ("global + L_j (no L_pos)", 2), ("unknown", 1),
    ]  # fmt: skip
    assert models[-1]["fgd"] == (metrics["fgd"], None)
    assert "| unknown | " in format_markdown(rows, "t", [])
    assert derive_label({"ablation": "my_row", "splits": {}}) == "my_row"


def test_single_seed_std_is_a_dash(tmp_path):
    write_job(tmp_path / "0", ablation_label="global", splits={"test": {"fgd": 1.5}})
    rows = aggregate(collect_results(tmp_path)[0])
    assert rows[-1]["fgd"] == (1.5, None) and rows[-1]["beat_align"] is None
    markdown = format_markdown(rows, "t", [])
    assert "| global | 1.5000 ± - | - | - | - | 1 |" in markdown


def test_val_split(multirun, tmp_path):
    out = tmp_path / "report"
    paths = write_report(multirun, out_dir=out, split="val")
    assert all(p.parent == out for p in paths.values())
    markdown = paths["markdown"].read_text()
    assert "val split" in markdown.splitlines()[0]
    mean, _ = expected("local", "fgd", "val")
    h = half_width([model_metrics("local", seed, "val")["fgd"] for seed in SEEDS])
    assert f"| local | {mean:.4f} ± {h:.4f} |" in markdown  # the first row: nothing to compare
    with pytest.raises(ValueError, match="split must be one of"):
        aggregate(collect_results(multirun)[0], split="train")


def test_malformed_json_names_the_file(multirun):
    bad = multirun / "3" / "results.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=r"malformed JSON in .*3/results\.json"):
        collect_results(multirun)
    bad.write_text(json.dumps({"seed": 0}))
    with pytest.raises(ValueError, match=r"3/results\.json has no 'splits'"):
        collect_results(multirun)


def test_empty_directory(tmp_path, capsys):
    (tmp_path / "0" / ".hydra").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="expected <job>/results.json"):
        collect_results(tmp_path)
    assert main([str(tmp_path)]) == 2
    out = " ".join(capsys.readouterr().out.split())
    assert out.startswith("error: no results.json found under")
    assert "written by globaldiff-train jobs" in out
    assert main([str(tmp_path / "nowhere")]) == 2
    assert "multirun directory not found" in capsys.readouterr().out


def test_cli_prints_the_table_and_writes_four_files(multirun, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")  # rich wraps cells at the default 80 columns
    out = tmp_path / "out"
    assert main([str(multirun), "--out", str(out), "--split", "val"]) == 0
    printed = capsys.readouterr().out
    assert "ground truth" in printed and "global + L_j + L_s + L_m" in printed
    assert "wrote" in printed and "ablation.png" in " ".join(printed.split())
    assert sorted(p.name for p in out.iterdir()) == [
        "ablation.csv", "ablation.md", "ablation.png", "ablation_steps.csv"
    ]  # fmt: skip
    assert "Change from the row above" in printed
    assert main([str(multirun)]) == 0
    assert (multirun / "ablation.md").is_file()


def test_report_aggregates_a_real_tiny_multirun(tiny_multirun):
    from globaldiff.cli.report import main

    assert main([str(tiny_multirun)]) == 0
    rows = aggregate(collect_results(tiny_multirun)[0])
    models = [(r["method"], r["seeds"]) for r in rows if r["kind"] == "model"]
    assert models == [("local", 2), ("global + L_j", 2)]
    assert rows[0]["method"] == "ground truth"
    for name in ("ablation.md", "ablation.csv", "ablation.png"):
        assert (tiny_multirun / name).is_file()
    evaluators = {
        json.loads(p.read_text())["evaluator"] for p in tiny_multirun.rglob("results.json")
    }
    assert len(evaluators) == 1  # every job scored by the same frozen evaluator
    for path in tiny_multirun.rglob("results.json"):  # which machine and code made each row
        result = json.loads(path.read_text())
        assert result["machine"]["cpu"] and "git_commit" in result["code"]


# --- uncertainty and significance: hand-made results.json files in the new format ---

BOOTSTRAP = {
    "method": "BCa",
    "unit": "10 s blocks",
    "blocks": 72,
    "resamples": 1000,
    "confidence": 0.95,
}
GT = {
    "gt_fgd": 0.5,
    "gt_beat_align": 0.66,
    "gt_diversity": 3.4,
    "gt_jitter": 1.2,
    "gt_fingertip_jitter": 3.5,
}
# Per row (paper labels, in the paper's order), per metric: the values of seeds 0, 1, 2.
SEEDED = {
    "local": {
        "fgd": [5.0, 5.2, 5.4],
        "beat_align": [0.50, 0.51, 0.52],
        "diversity": [3.0, 3.1, 3.2],
        "face_mse": [0.010, 0.011, 0.012],
        "jitter": [1.00, 1.01, 1.02],
        "fingertip_jitter": [3.0, 3.1, 3.2],
    },
    "global": {
        "fgd": [3.0, 3.1, 3.2],
        "beat_align": [0.60, 0.61, 0.62],
        "diversity": [3.05, 3.15, 3.25],
        "face_mse": [0.005, 0.006, 0.007],
        "jitter": [1.25, 1.26, 1.27],
        "fingertip_jitter": [4.0, 4.1, 4.2],
    },
    "global + L_j": {
        "fgd": [2.9, 3.3, 3.0],
        "beat_align": [0.70, 0.71, 0.72],
        "diversity": [3.5, 3.6, 3.7],
        "face_mse": [0.0052, 0.0058, 0.0066],
        "jitter": [1.40, 1.41, 1.42],
        "fingertip_jitter": [3.6, 3.5, 3.7],
    },
}


def ci(value: float, half: float) -> list[float]:
    return [value - half, value + half]


def new_split(values: dict[str, float], half: float = 0.01, **extra) -> dict:
    """A split dict as the new evaluation writes it: every metric with its ``_ci``."""
    metrics = {**values, **GT, **extra}
    out = dict(metrics)
    for key, value in metrics.items():
        out[f"{key}_ci"] = None if value is None else ci(value, half * max(abs(value), 1e-3))
    out.update(
        num_sequences=8, num_frames=7200, fgd_rows=450, protocol="beat2", bootstrap=BOOTSTRAP
    )
    return out


def seeded_like(root: Path) -> Path:
    """3 rows x 3 seeds of new-format results.json files (SEEDED) under ``root``."""
    for r, (label, metrics) in enumerate(SEEDED.items()):
        for seed in range(3):
            values = {key: series[seed] for key, series in metrics.items()}
            write_job(
                root / f"{r}_{seed}",
                ablation_label=label,
                seed=seed,
                splits={"test": new_split(values)},
            )
    return root


@pytest.fixture
def seeded(tmp_path) -> Path:
    return seeded_like(tmp_path)


def row_of(rows, method):
    return next(r for r in rows if r["method"] == method)


def body_of(markdown: str) -> tuple[list[str], dict[str, list[str]]]:
    table = table_lines(markdown)
    return table[0], {cells[0]: cells[1:] for cells in table[1:]}


def test_t_interval_half_width_by_hand(seeded):
    rows = aggregate(collect_results(seeded)[0])
    for label, metrics in SEEDED.items():
        row = row_of(rows, label)
        for key, values in metrics.items():
            st = row["stats"][key]
            assert st.n == 3 and st.values == tuple(values)
            np.testing.assert_allclose(st.mean, np.mean(values), rtol=1e-12)
            np.testing.assert_allclose(st.std, np.std(values, ddof=1), rtol=1e-12)
            np.testing.assert_allclose(st.half_width, half_width(values), rtol=1e-9)
            assert st.interval_kind == "t"
            np.testing.assert_allclose(
                st.interval, (st.mean - st.half_width, st.mean + st.half_width)
            )
            # the per-job bootstrap intervals are kept, and their mean half-width
            assert st.intervals == tuple(tuple(ci(v, 0.01 * abs(v))) for v in values)
            np.testing.assert_allclose(st.boot_half_width, 0.01 * np.mean(np.abs(values)))
            assert row[key] == (st.mean, st.std)  # the (mean, std) pair as before
    np.testing.assert_allclose(stats.t.ppf(0.975, 2), T975[2], rtol=1e-12)
    _, body = body_of(build_report(seeded).markdown())
    values = SEEDED["local"]["beat_align"]
    assert body["local"][1] == f"{np.mean(values):.4f} ± {half_width(values):.4f}"
    assert summarize([]) is None and summarize([2.0]).half_width is None


def test_single_seed_cell_shows_the_bootstrap_interval(tmp_path):
    write_job(
        tmp_path / "0",
        ablation_label="global",
        seed=0,
        splits={
            "test": new_split(
                {
                    "fgd": None,
                    "beat_align": 0.71,
                    "diversity": 3.1,
                    "face_mse": 0.003,
                    "jitter": 1.9,
                    "fingertip_jitter": 4.2,
                }
            )
        },
    )
    path = tmp_path / "0" / "results.json"
    data = json.loads(path.read_text())
    data["splits"]["test"]["beat_align_ci"] = [0.69, 0.73]
    path.write_text(json.dumps(data))
    report = build_report(tmp_path)
    header, body = body_of(report.markdown())
    assert header == [
        "method",
        "FGD ↓",
        "BeatAlign ↑",
        "Diversity ↑",
        "MSE ↓",
        "Jitter →GT",
        "Fingertip jitter →GT",
        "seeds",
    ]
    cells = body["global"]
    assert cells[0] == "-"  # fgd null: no evaluator
    assert cells[1] == "0.7100 [0.6900, 0.7300]"
    assert cells[4] == "1.9000 [1.8810, 1.9190]"
    st = report.rows[-1]["stats"]["beat_align"]
    assert st.n == 1 and st.std is None and st.half_width is None
    assert st.interval == (0.69, 0.73) and st.interval_kind == "job"
    np.testing.assert_allclose(st.boot_half_width, 0.02)
    assert body["*ground truth*"][4] == "1.2000 [1.1880, 1.2120]"  # gt_jitter, gt_jitter_ci
    assert "global: values missing (of 1 job(s)): fgd in 1." in report.notes
    # without a _ci the single-seed cell stays `± -`
    write_job(tmp_path / "0", ablation_label="global", splits={"test": {"beat_align": 0.71}})
    assert "| global | - | 0.7100 ± - |" in build_report(tmp_path).markdown()


def test_welch_p_values_match_scipy(seeded):
    report = build_report(seeded)
    rows = report.rows
    order = list(SEEDED)
    for key in ("fgd", "beat_align", "diversity", "face_mse"):
        for above, label in itertools.pairwise(order):
            comparison = row_of(rows, label)["vs_previous"][key]
            expected_p = stats.ttest_ind(
                SEEDED[label][key], SEEDED[above][key], equal_var=False
            ).pvalue
            assert comparison.test == "welch" and comparison.other == above
            np.testing.assert_allclose(comparison.p_value, expected_p, rtol=1e-12)
            assert comparison.significant is bool(expected_p < 0.05)
        assert row_of(rows, "local")["vs_previous"][key] is None  # the first model row
    # the jitter metrics are tested on the distance to the ground truth's value
    distance = {
        label: np.abs(np.array(m["jitter"]) - GT["gt_jitter"]) for label, m in SEEDED.items()
    }
    expected_p = stats.ttest_ind(distance["global"], distance["local"], equal_var=False).pvalue
    np.testing.assert_allclose(
        row_of(rows, "global")["vs_previous"]["jitter"].p_value, expected_p, rtol=1e-9
    )
    # the same p-values in the CSV
    paths = report.write()
    with paths["csv"].open(newline="") as handle:
        csv_rows = {r["method"]: r for r in csv.DictReader(handle)}
    expected_p = stats.ttest_ind(
        SEEDED["global"]["beat_align"], SEEDED["local"]["beat_align"], equal_var=False
    ).pvalue
    np.testing.assert_allclose(float(csv_rows["global"]["beat_align_p_prev"]), expected_p)
    assert csv_rows["global"]["beat_align_sig_prev"] == "yes"
    assert csv_rows["local"]["beat_align_p_prev"] == "" == csv_rows["local"]["beat_align_sig_prev"]


def welch_interval_by_hand(a, b, confidence=0.95) -> tuple[float, float, float]:
    """Welch's interval of mean(a) - mean(b) and its p, from the textbook formulas."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se = np.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    delta = a.mean() - b.mean()
    half = stats.t.ppf(0.5 + confidence / 2, df) * se
    return delta - half, delta + half, 2 * stats.t.sf(abs(delta) / se, df)


def test_step_effects_are_welch_intervals_of_the_difference(seeded):
    """Each step: the difference of the means, Welch's 95% interval of it and its p, the same in
    the Markdown section and in ablation_steps.csv; the jitter columns on the values."""
    report = build_report(seeded)
    steps = step_effects(report.rows)
    order = list(SEEDED)
    assert [(s["method"], s["previous"]) for s in steps] == [
        (b, a) for a, b in itertools.pairwise(order)
    ]
    for step in steps:
        for key in ("fgd", "beat_align", "diversity", "face_mse", "jitter", "fingertip_jitter"):
            row, above = SEEDED[step["method"]][key], SEEDED[step["previous"]][key]
            diff = step["differences"][key]
            lo, hi, p = welch_interval_by_hand(row, above)
            np.testing.assert_allclose(diff.delta, np.mean(row) - np.mean(above), atol=1e-12)
            np.testing.assert_allclose([diff.lo, diff.hi, diff.p_value], [lo, hi, p], rtol=1e-9)
    fgd = steps[0]["differences"]["fgd"]  # global - local: -2.1, clearly below 0
    assert fgd.hi < 0 and fgd.p_value < 0.05
    markdown = report.markdown()
    section = markdown[markdown.index("## Change from the row above") :]
    assert f"| global vs local | {format_difference(fgd)} |" in section
    assert "excludes 0" in section and "p=" in format_difference(fgd)
    paths = report.write()
    with paths["steps_csv"].open(newline="") as handle:
        lines = list(csv.DictReader(handle))
    assert [(r["method"], r["previous"]) for r in lines] == [
        (b, a) for a, b in itertools.pairwise(order)
    ]
    np.testing.assert_allclose(
        [float(lines[0][f"fgd_{s}"]) for s in ("delta", "lo", "hi", "p", "p_holm")],
        [fgd.delta, fgd.lo, fgd.hi, fgd.p_value, fgd.p_holm],
    )
    # Holm over the whole section: every tested step and metric is one family
    tested = [d for step in steps for d in step["differences"].values() if d.p_value is not None]
    assert len(tested) == len(steps) * 6
    np.testing.assert_allclose(
        [d.p_holm for d in tested], holm_adjust([d.p_value for d in tested]), rtol=1e-12
    )
    assert all(d.p_value <= d.p_holm <= 1 for d in tested)
    assert f"Holm {fgd.p_holm:.2g}" in format_difference(fgd) and "Holm's step-down" in section


def test_holm_adjust_by_hand():
    """Holm (1979) on four p-values: sorted 0.005, 0.01, 0.03, 0.04 -> x4, x3, x2, x1, each
    at least the one before it, capped at 1."""
    np.testing.assert_allclose(holm_adjust([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(holm_adjust([0.5, 0.3]), [0.6, 0.6])
    np.testing.assert_allclose(holm_adjust([0.04]), [0.04])
    assert holm_adjust([]) == []


def test_a_step_from_one_seed_has_no_interval():
    one = summarize([2.0], [(1.5, 2.5)])
    three = summarize([1.0, 1.2, 1.1])
    assert difference(one, three).lo is None and difference(one, three).p_value is None
    np.testing.assert_allclose(difference(one, three).delta, 0.9)
    assert format_difference(difference(one, three)) == "+0.9"
    assert difference(None, three) is None and format_difference(None) == "-"
    flat = difference(summarize([1.0, 1.0]), summarize([1.0, 1.0]))
    assert (flat.delta, flat.lo, flat.hi, flat.p_value) == (0.0, 0.0, 0.0, 1.0)


def test_one_model_row_has_no_steps(tmp_path):
    write_job(tmp_path / "0", ablation_label="global", seed=0, splits={"test": {"fgd": 1.0}})
    report = build_report(tmp_path)
    assert step_effects(report.rows) == [] and "Change from the row above" not in report.markdown()


def test_separated_rows_unmarked_overlapping_rows_marked(seeded):
    _, body = body_of(build_report(seeded).markdown())
    # clearly separated seeds (local 0.50-0.52 -> global 0.60-0.62): a real difference, no mark
    assert not body["global"][1].endswith(("†", "≈"))
    assert not body["global"][0].endswith("†")  # FGD 5.0-5.4 -> 3.0-3.2
    # overlapping seeds: diversity 3.0-3.2 -> 3.05-3.25, FGD 3.0-3.2 -> 2.9-3.3: marked
    assert body["global"][2].endswith("†")
    assert body["global + L_j"][0].endswith("†")
    # BeatAlign 0.60-0.62 -> 0.70-0.72: the best row, clearly better than the row above
    assert body["global + L_j"][1].startswith("**") and body["global + L_j"][1].endswith("**")
    # MSE 0.005-0.007 -> 0.0052-0.0066: marked
    assert body["global + L_j"][3].endswith("** †")


def test_best_row_bold_and_not_significantly_worse_rows_marked(seeded):
    rows = build_report(seeded).rows
    _, body = body_of(build_report(seeded).markdown())
    # FGD: global + L_j (mean 3.067) is best, global (3.1) is not significantly worse
    assert body["global + L_j"][0].startswith("**") and body["global + L_j"][0].endswith("** †")
    assert body["global"][0].endswith("≈") and not body["local"][0].endswith("≈")
    best = row_of(rows, "global")["vs_best"]["fgd"]
    assert best.other == "global + L_j" and best.significant is False
    np.testing.assert_allclose(
        best.p_value,
        stats.ttest_ind(
            SEEDED["global"]["fgd"], SEEDED["global + L_j"]["fgd"], equal_var=False
        ).pvalue,
    )
    assert row_of(rows, "global + L_j")["vs_best"]["fgd"] is None  # the best row itself
    # MSE: global + L_j (0.00587) is best but not significantly better than global (0.006):
    # bold with † (vs the row above), and global is ≈ (vs the best)
    assert body["global + L_j"][3].startswith("**") and body["global + L_j"][3].endswith("** †")
    assert body["global"][3].endswith("≈") and not body["global"][3].startswith("**")
    # BeatAlign: the best row wins clearly: nobody is ≈
    assert not any(cells[1].endswith("≈") for cells in body.values())


def test_jitter_bold_is_closest_to_ground_truth(seeded):
    markdown = build_report(seeded).markdown()
    header, body = body_of(markdown)
    assert header[5:7] == ["Jitter →GT", "Fingertip jitter →GT"]
    # jitter: local is the smallest (1.01) but global (1.26) is closest to gt_jitter 1.2
    assert body["global"][4].startswith("**") and not body["local"][4].startswith("**")
    # fingertip: local (3.1) is the smallest, global + L_j (3.6) closest to 3.5
    assert body["global + L_j"][5].startswith("**")
    assert not body["local"][5].startswith("**") and not body["global"][5].startswith("**")
    assert body["*ground truth*"][4] == "1.2000 ± 0.0000"
    assert "closest to the ground truth" in markdown and "not when smallest" in markdown


def test_single_seed_rows_use_interval_overlap(tmp_path):
    root = tmp_path / "runs"
    jobs = {  # label: (beat_align, its bootstrap interval)
        "local": (0.50, [0.48, 0.52]),
        "global": (0.51, [0.49, 0.53]),  # overlaps local's: not significant
        "global + L_j": (0.60, [0.58, 0.62]),  # disjoint from global's: significant
        "global + L_j + L_s": (0.61, None),  # no interval: undecided
    }
    for i, (label, (value, interval)) in enumerate(jobs.items()):
        split = {"beat_align": value, "fgd": 1.0 + i, "fgd_ci": None}
        if interval is not None:
            split["beat_align_ci"] = interval
        write_job(root / str(i), ablation_label=label, seed=0, splits={"test": split})
    for seed, value in enumerate([0.615, 0.625, 0.62]):  # 3 seeds vs the one-seed row above
        write_job(
            root / f"m{seed}",
            ablation_label="global + L_j + L_s + L_m",
            seed=seed,
            splits={"test": {"beat_align": value}},
        )
    report = build_report(root)
    rows = report.rows
    assert row_of(rows, "global")["vs_previous"]["beat_align"].overlap is True
    assert row_of(rows, "global")["vs_previous"]["beat_align"].significant is False
    assert row_of(rows, "global + L_j")["vs_previous"]["beat_align"].significant is True
    undecided = row_of(rows, "global + L_j + L_s")["vs_previous"]["beat_align"]
    assert undecided.test is None and undecided.significant is None
    # 3 seeds after a one-seed row without an interval: undecided too
    assert row_of(rows, "global + L_j + L_s + L_m")["vs_previous"]["beat_align"].test is None
    _, body = body_of(report.markdown())
    assert body["global"][1] == "0.5100 [0.4900, 0.5300] †"
    assert body["global + L_j"][1] == "0.6000 [0.5800, 0.6200] ≈"  # overlaps the best (0.61)
    assert body["global + L_j + L_s"][1] == "0.6100 ± -"
    assert body["global + L_j + L_s + L_m"][1].startswith("**0.6200 ± ")
    # one seed against three: the bootstrap interval against the t-interval
    three = summarize([0.605, 0.615, 0.61])
    one = summarize([0.60], [(0.58, 0.62)])
    assert compare_stats(one, three).overlap is True
    assert compare_stats(summarize([0.70], [(0.69, 0.71)]), three).significant is True
    with (report.write()["csv"]).open(newline="") as handle:
        csv_rows = {r["method"]: r for r in csv.DictReader(handle)}
    assert csv_rows["global"]["beat_align_p_prev"] == "overlap"
    assert csv_rows["global"]["beat_align_sig_prev"] == "no"
    assert csv_rows["global + L_j"]["beat_align_p_prev"] == "no overlap"
    assert csv_rows["global + L_j"]["beat_align_p_best"] == "overlap"
    assert csv_rows["global + L_j + L_s"]["beat_align_p_prev"] == ""
    assert csv_rows["global + L_j + L_s"]["beat_align_sig_prev"] == ""
    assert csv_rows["global"]["beat_align_interval"] == "job"
    assert (csv_rows["global"]["beat_align_lo"], csv_rows["global"]["beat_align_hi"]) == (
        "0.49",
        "0.53",
    )
    caption = plot_caption(rows)
    assert "Student t" in caption and "the job's own interval over test blocks" in caption
    assert "no bar for a one-seed value without one" in caption
    assert "no bar" not in plot_caption(build_report(seeded_like(tmp_path / "3x3")).rows)


def test_identical_seed_values_are_not_significant():
    same = summarize([1.0, 1.0])
    assert compare_stats(same, summarize([1.0, 1.0])).significant is False
    assert compare_stats(same, summarize([2.0, 2.0])).significant is True
    assert compare_stats(same, None) is None


def test_old_format_files_still_report(multirun):
    """The fixture's results.json files predate intervals and jitter: no new columns, t cells,
    no evaluation-settings note, and a new-format job among them is fine."""
    report = build_report(multirun)
    header, body = body_of(report.markdown())
    assert header == ["method", "FGD ↓", "BeatAlign ↑", "Diversity ↑", "MSE ↓", "seeds"]
    assert all(r["jitter"] is None and r["stats"]["jitter"] is None for r in report.rows)
    assert not any("protocol" in note or "bootstrap" in note for note in report.notes)
    assert "closest to the ground truth" not in report.markdown()
    values = [model_metrics("local", seed)["diversity"] for seed in SEEDS]
    assert body["local"][2] == f"**{np.mean(values):.4f} ± {half_width(values):.4f}**"
    # one new-format job among old ones
    split = new_split(model_metrics("global", 2))
    write_job(multirun / "new", ablation_label="global", seed=2, splits={"test": split})
    report = build_report(multirun)
    row = row_of(report.rows, "global")
    assert row["seeds"] == 3 and row["stats"]["fgd"].intervals.count(None) == 2
    note = next(n for n in report.notes if "protocol" in n)
    assert "not recorded by 10 job(s)" in note
    report.write()


def test_notes_state_seeds_protocol_bootstrap_and_fgd_rows_once(seeded, tmp_path):
    report = build_report(seeded)
    notes = report.notes
    assert "seeds per model row: 3 (every row)." in notes
    evaluation = [n for n in notes if "protocol" in n]
    assert evaluation == [
        "evaluation protocol `beat2`; per-job intervals: 95% BCa bootstrap over 10 s blocks of "
        "the recordings (72 blocks, 1000 resamples); FGD feature rows: 450."
    ]
    assert report.markdown().count("BCa") == 1
    # as the evaluation writes it: the FGD interval method and a resampling seed (not compared)
    for seed, path in enumerate(sorted(seeded.rglob("results.json"))):
        data = json.loads(path.read_text())
        data["splits"]["test"]["bootstrap"].update(fgd_method="jackknife", seed=seed)
        path.write_text(json.dumps(data))
    (note,) = [n for n in build_report(seeded).notes if "protocol" in n]
    assert "(72 blocks, 1000 resamples, FGD: jackknife); FGD feature rows: 450." in note
    assert "differs" not in note
    # interval settings under "interval", by a jackknife: named as such
    for path in sorted(seeded.rglob("results.json")):
        data = json.loads(path.read_text())
        test = data["splits"]["test"]
        test["interval"] = {**test.pop("bootstrap"), "method": "jackknife"}
        del test["interval"]["resamples"]
        path.write_text(json.dumps(data))
    (note,) = [n for n in build_report(seeded).notes if "protocol" in n]
    assert (
        "per-job intervals: 95% jackknife over 10 s blocks of the recordings (72 blocks, " in note
    )
    # mixed protocols are called out
    path = seeded / "0_0" / "results.json"
    data = json.loads(path.read_text())
    data["splits"]["test"]["protocol"] = "strict"
    path.write_text(json.dumps(data))
    write_job(
        seeded / "3_0",
        ablation_label="global + L_j + L_s",
        seed=0,
        splits={"test": {"beat_align": 0.8}},
    )
    notes = build_report(seeded).notes
    assert "seeds per model row: local 3, global 3, global + L_j 3, global + L_j + L_s 1." in notes
    note = next(n for n in notes if "protocol" in n)
    assert "differs between jobs: `beat2` (8 job(s)), `strict` (1 job(s))" in note
    assert note.endswith("rows evaluated differently are not comparable.")


def test_csv_columns_with_jitter(seeded):
    paths = write_report(seeded)
    with paths["csv"].open(newline="") as handle:
        reader = csv.DictReader(handle)
        rows = {r["method"]: r for r in reader}
        columns = reader.fieldnames
    per_metric = [
        "mean",
        "std",
        "n",
        "half_width",
        "lo",
        "hi",
        "interval",
        "boot_half_width",
        "p_prev",
        "sig_prev",
        "p_best",
        "sig_best",
    ]
    expected_columns = ["method", "split", "seeds"]
    for key in ("fgd", "beat_align", "diversity", "face_mse", "jitter", "fingertip_jitter"):
        expected_columns += [f"{key}_{stat}" for stat in per_metric]
        if "jitter" in key:
            expected_columns.append(f"{key}_gt_gap")
    assert columns == expected_columns
    assert list(rows) == ["ground truth", "local", "global", "global + L_j"]
    row = rows["global"]
    values = SEEDED["global"]["jitter"]
    np.testing.assert_allclose(float(row["jitter_half_width"]), half_width(values), rtol=1e-9)
    np.testing.assert_allclose(float(row["jitter_boot_half_width"]), 0.01 * np.mean(values))
    np.testing.assert_allclose(float(row["jitter_gt_gap"]), abs(np.mean(values) - 1.2))
    np.testing.assert_allclose(
        float(row["fgd_p_best"]),
        stats.ttest_ind(
            SEEDED["global"]["fgd"], SEEDED["global + L_j"]["fgd"], equal_var=False
        ).pvalue,
    )
    assert row["fgd_sig_best"] == "no" and rows["global + L_j"]["fgd_p_best"] == ""
    assert rows["ground truth"]["face_mse_mean"] == "" and rows["ground truth"]["seeds"] == "9"
    png = paths["png"].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_cli_prints_marks_and_legend(seeded, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "400")
    assert main([str(seeded)]) == 0
    printed = capsys.readouterr().out
    assert "†" in printed and "≈" in printed and "Jitter →GT" in printed
    assert "legend: significance: when both rows have >= 2 seeds" in " ".join(printed.split())


def test_per_part_fgd_columns_when_jobs_have_them(tmp_path):
    """Jobs scored with metrics.part_evaluators carry fgd_body / fgd_hands: the table, the CSV
    and the comparisons take them like any metric (lower is better), with intervals over seeds."""
    parts = {
        "local": ([2.0, 2.2, 2.4], [9.0, 9.5, 10.0]),
        "global": ([2.1, 2.3, 2.2], [5.0, 5.1, 5.2]),
    }
    for r, (label, (body, hands)) in enumerate(parts.items()):
        for seed in range(3):
            values = {key: series[seed] for key, series in SEEDED[label].items()}
            extra = {"fgd_body": body[seed], "fgd_hands": hands[seed],
                     "gt_fgd_body": 0.1, "gt_fgd_hands": 0.2}  # fmt: skip
            write_job(tmp_path / f"{r}_{seed}", ablation_label=label, seed=seed,
                      splits={"test": new_split(values, **extra)})  # fmt: skip
    rows = aggregate(collect_results(tmp_path)[0])
    for label, (body, hands) in parts.items():
        row = row_of(rows, label)
        np.testing.assert_allclose(row["stats"]["fgd_body"].mean, np.mean(body), rtol=1e-12)
        np.testing.assert_allclose(row["stats"]["fgd_hands"].half_width, half_width(hands))
    assert row_of(rows, "ground truth")["stats"]["fgd_hands"].mean == pytest.approx(0.2)
    # hands: global's 5.1 +- 0.25 is clearly below local's 9.5 +- 1.24; body: no difference
    assert row_of(rows, "global")["vs_previous"]["fgd_hands"].significant
    assert not row_of(rows, "global")["vs_previous"]["fgd_body"].significant
    paths = write_report(tmp_path)
    header, _ = body_of(paths["markdown"].read_text())
    assert "FGD body ↓" in header and "FGD hands ↓" in header
    with paths["csv"].open(newline="") as handle:
        columns = csv.DictReader(handle).fieldnames
    assert "fgd_body_mean" in columns and "fgd_hands_p_prev" in columns
