"""Error accumulation in trained models: the per-depth statistics, and ``globaldiff-analyze
model-error-depth`` on two tiny generators (local and global) trained here."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from scipy import stats

from globaldiff.analysis.model_error import depth_profiles
from globaldiff.cli.train import train
from globaldiff.kinematics import Skeleton

from ..configs import FAST, compose_config


def test_depth_profiles_mean_and_t_interval_over_checkpoints():
    depth = np.array(Skeleton.smplx().depth)
    seeds = [np.full(55, 0.01), np.full(55, 0.03), depth * 0.01]  # metres per joint
    (profile,) = depth_profiles({"full": seeds})
    assert profile.checkpoints == 3 and list(profile.depth) == list(range(depth.max() + 1))
    per_depth = np.array([[0.01] * len(profile.depth), [0.03] * len(profile.depth),
                          0.01 * profile.depth])  # fmt: skip
    np.testing.assert_allclose(profile.mean, per_depth.mean(0))
    half = stats.t.ppf(0.975, 2) * per_depth.std(0, ddof=1) / np.sqrt(3)
    np.testing.assert_allclose(profile.high - profile.mean, half)
    (single,) = depth_profiles({"one": seeds[:1]})
    np.testing.assert_allclose(single.low, single.high)  # no interval from one seed


@pytest.fixture(scope="module")
def generators(tmp_path_factory):
    root = tmp_path_factory.mktemp("model_error")
    checkpoints = {}
    for kind in ("local", "global"):
        cfg = compose_config(
            root / kind, ["task=generator", "loss.latent=0", f"representation={kind}", *FAST]
        )
        checkpoints[kind] = train(cfg)["last_ckpt"]
    return root, checkpoints, cfg.paths.cache_dir


def test_the_command_writes_depth_profiles(generators, tmp_path):
    from globaldiff.cli.analyze import main

    _, checkpoints, cache_dir = generators
    out = tmp_path / "depth"
    code = main(
        ["model-error-depth", "--checkpoint", f"local={checkpoints['local']}",
         "--checkpoint", f"global={checkpoints['global']}",
         "--checkpoint", f"global={checkpoints['global']}", "--windows", "4", "--out", str(out),
         f"paths.cache_dir={cache_dir}", "data.synthetic.eval_minutes=1.0"]
    )  # fmt: skip
    assert code == 0
    with open(out / "model_error_depth.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert {r["label"] for r in rows} == {"local", "global", "seed held still"}
    by = {(r["label"], int(r["depth"])): r for r in rows}
    assert by[("global", 0)]["checkpoints"] == "2"
    assert float(by[("local", 0)]["mean_error_m"]) == 0.0  # pelvis-relative: the root is exact
    assert all(float(r["mean_error_m"]) > 0 for r in rows if int(r["depth"]) > 0)
    assert (out / "model_error_depth.png").stat().st_size > 10_000
    with open(out / "model_error_joints.csv") as handle:
        assert len(list(csv.DictReader(handle))) == 55 * 4  # 3 checkpoints and the reference


def test_a_missing_checkpoint_is_one_clear_error(tmp_path, capsys):
    from globaldiff.cli.analyze import main

    assert main(["model-error-depth", "--checkpoint", f"x={tmp_path}/none.ckpt",
                 "--out", str(tmp_path)]) == 2  # fmt: skip
    assert "no checkpoint at" in capsys.readouterr().out
