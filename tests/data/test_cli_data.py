"""``globaldiff-data``: ``inspect`` counts, JSON, and a one-line non-zero exit on a bad file;
``synthetic --eval-minutes``."""

from __future__ import annotations

import csv
import json

import pytest

from globaldiff.cli.data import main
from globaldiff.data.synthetic import minimum_minutes


def test_inspect_json_counts(tiny_corpus, capsys):
    assert main(["inspect", str(tiny_corpus), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["recordings"] == {"train": 3, "val": 1, "test": 1, "additional": 1}
    assert summary["speakers"] == [1, 2]
    assert summary["frames"] == 150 + 120 + 90 + 130 + 100 + 80
    assert summary["seconds"] == summary["frames"] / 30
    # windows of 60 every 20: 150 -> 5, 120 -> 4, 130 -> 4 | 90 -> 2 | 100 -> 3 | 80 -> 2
    assert summary["windows"] == {"train": 13, "val": 2, "test": 3, "additional": 2}


def test_inspect_table_and_speaker_filter(tiny_corpus, capsys):
    assert main(["inspect", str(tiny_corpus), "--speakers", "2"]) == 0
    out = capsys.readouterr().out
    assert "every file passed its checks" in out and "additional" in out
    assert (
        main(
            [
                "inspect",
                str(tiny_corpus),
                "--speakers",
                "2",
                "--json",
                "--window",
                "30",
                "--stride",
                "30",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["windows"]["train"] == 4


def test_inspect_bad_file_exits_non_zero_naming_it(tiny_corpus, capsys):
    (tiny_corpus / "wave16k" / "1_alice_0_3_3.wav").unlink()
    assert main(["inspect", str(tiny_corpus), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1_alice_0_3_3.wav" in err[0]


def _split_counts(root) -> dict[str, int]:
    with open(root / "train_test_split.csv", newline="") as handle:
        types = [row["type"] for row in csv.DictReader(handle)]
    return {t: types.count(t) for t in sorted(set(types))}


def test_synthetic_eval_minutes_flag(tmp_path, capsys):
    small = ["--speakers", "1", "--minutes", str(minimum_minutes(1))]
    assert main(["synthetic", "--out", str(tmp_path / "default"), *small]) == 0
    # The default, as conf/data/synthetic.yaml: 4 minutes of val and of test, 8 x 30 s each.
    assert _split_counts(tmp_path / "default") == {
        "additional": 1, "test": 8, "train": 1, "val": 8
    }  # fmt: skip
    assert main(["synthetic", "--out", str(tmp_path / "one"), *small, "--eval-minutes", "1"]) == 0
    assert _split_counts(tmp_path / "one") == {"additional": 1, "test": 2, "train": 1, "val": 2}
    assert (
        main(["synthetic", "--out", str(tmp_path / "none"), *small, "--eval-minutes", "None"]) == 0
    )
    assert _split_counts(tmp_path / "none") == {"additional": 1, "test": 1, "train": 1, "val": 1}
    capsys.readouterr()

    assert main(["synthetic", "--out", str(tmp_path / "zero"), *small, "--eval-minutes", "0"]) == 2
    assert "eval_minutes must be a positive number" in capsys.readouterr().out
    assert not (tmp_path / "zero").exists()
    with pytest.raises(SystemExit) as exit_info:
        main(["synthetic", "--out", str(tmp_path / "bad"), "--eval-minutes", "four"])
    assert exit_info.value.code == 2
    assert "eval-minutes must be a number or 'none'" in capsys.readouterr().err
