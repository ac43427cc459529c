"""The FGD ruler's self-check on the shipped evaluator: FGD rises with the noise, a still pose
lands far away, and ``globaldiff-analyze fgd-ruler`` writes its CSV and PNG."""

from __future__ import annotations

import csv

import pytest

from ..configs import FAST, compose_config


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """The shipped FGD evaluator of the synthetic corpus (globaldiff.rulers): the ruler every
    synthetic figure is measured with, on the test corpus (another draw of the same motion)."""
    from globaldiff.rulers import RULER_DIR

    (evaluator,) = RULER_DIR.glob("evaluator-*.pt")
    return tmp_path_factory.mktemp("ruler"), str(evaluator)


@pytest.fixture(scope="module")
def probes(trained):
    from hydra.utils import instantiate

    from globaldiff.analysis.fgd_ruler import fgd_ruler
    from globaldiff.lightning.evaluation import load_evaluator, mean_pose_frame
    from globaldiff.representation import MotionRepresentation

    root, ckpt = trained
    cfg = compose_config(root / "data", [*FAST])
    data = instantiate(cfg.data, representation="global", audio=instantiate(cfg.audio))
    data.setup("test")
    evaluator = load_evaluator(ckpt)
    assert evaluator.validation_summary["val/recon_rel"] < 1.0  # it reconstructs something
    ruler = fgd_ruler(
        evaluator, data.recordings("val"), MotionRepresentation("global"),
        mean_pose_frame(data.stats["motion_mean"]), other_split=data.recordings("test"),
    )  # fmt: skip
    return {p.probe: p for p in ruler}


@pytest.mark.parametrize("space", ["local", "global"])
def test_fgd_rises_monotonically_with_the_noise(probes, space):
    values = [probes[f"noise {space} {sigma:g}"].fgd for sigma in (0.01, 0.03, 0.1)]
    assert values[0] < values[1] < values[2], values


def test_every_probe_has_rows_and_an_interval(probes):
    assert set(probes) >= {"other split", "halves", "other recording", "time shift", "mean pose"}
    for probe in probes.values():
        assert probe.rows > 0 and probe.fgd >= 0
        assert probe.fgd_lo is not None and probe.fgd_lo <= probe.fgd <= probe.fgd_hi


def test_a_still_pose_is_far_from_real_motion(probes):
    # Every floor (real motion against real motion) sits below the still mean pose, and so does
    # the strongest noise: the ruler orders "moves like the data" before "does not move".
    far = probes["mean pose"].fgd
    for name in ("other split", "halves", "time shift", "noise local 0.1", "noise global 0.1"):
        assert probes[name].fgd < far, name


def test_the_command_writes_csv_and_png(trained, tmp_path):
    from globaldiff.cli.analyze import main

    root, ckpt = trained
    cfg = compose_config(root / "data", [*FAST])
    out = tmp_path / "ruler"
    overrides = [f"evaluator_ckpt_path={ckpt}", f"paths.cache_dir={cfg.paths.cache_dir}",
                 "data.synthetic.eval_minutes=1.0"]  # fmt: skip
    assert main(["fgd-ruler", "--out", str(out), "--split", "val", *overrides]) == 0
    with open(out / "fgd_ruler.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert {r["probe"] for r in rows} >= {"halves", "mean pose", "noise global 0.1"}
    assert (out / "fgd_ruler.png").stat().st_size > 10_000
