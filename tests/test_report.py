"""``globaldiff-report``: fake multiruns of results.json files aggregate into the ablation table."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from globaldiff.cli.report import main
from globaldiff.report import (
    PAPER_ROWS,
    aggregate,
    build_report,
    collect_results,
    derive_label,
    format_markdown,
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


def table_lines(markdown: str) -> list[list[str]]:
    rows = [line for line in markdown.splitlines() if line.startswith("| ") and "---" not in line]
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
    mean, std = expected("global", "fgd")
    assert body["global"][0] == f"{mean:.4f} ± {std:.4f}"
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


def test_write_report_csv_and_png(multirun):
    paths = write_report(multirun)
    assert set(paths) == {"markdown", "csv", "png"}
    assert all(p.parent == multirun and p.is_file() for p in paths.values())
    assert not list(multirun.glob(".*.tmp*"))  # atomic writes left no temporary files
    with paths["csv"].open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0]) == [
        "method", "split", "seeds", "fgd_mean", "fgd_std", "beat_align_mean", "beat_align_std",
        "diversity_mean", "diversity_std", "face_mse_mean", "face_mse_std",
    ]  # fmt: skip
    assert [r["method"] for r in rows] == ["ground truth", "random clip", "mean pose", *PAPER_ROWS]
    assert rows[0]["face_mse_mean"] == "" and rows[0]["face_mse_std"] == ""
    for row in rows[3:]:
        name = next(n for n, label in LABELS.items() if label == row["method"])
        assert row["split"] == "test" and row["seeds"] == "2"
        for key in ("fgd", "beat_align", "diversity", "face_mse"):
            np.testing.assert_allclose(
                (float(row[f"{key}_mean"]), float(row[f"{key}_std"])), expected(name, key)
            )
    png = paths["png"].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_missing_job_and_split_fallback_are_noted(multirun):
    (multirun / "10" / ".hydra").mkdir(parents=True)
    (multirun / "10" / ".hydra" / "overrides.yaml").write_text("- seed=2\n")
    paper_job(multirun / "11", "global", 2, splits=("val",))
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
    mean, std = expected("local", "fgd", "val")
    assert f"| local | {mean:.4f} ± {std:.4f} |" in markdown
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


def test_cli_prints_the_table_and_writes_three_files(multirun, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")  # rich wraps cells at the default 80 columns
    out = tmp_path / "out"
    assert main([str(multirun), "--out", str(out), "--split", "val"]) == 0
    printed = capsys.readouterr().out
    assert "ground truth" in printed and "global + L_j + L_s + L_m" in printed
    assert "wrote" in printed and "ablation.png" in " ".join(printed.split())
    assert sorted(p.name for p in out.iterdir()) == ["ablation.csv", "ablation.md", "ablation.png"]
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
