"""Error accumulation in trained models: the per-depth statistics, and ``globaldiff-analyze
model-error-depth`` on two tiny generators (local and global) trained here."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch
from scipy import stats

from globaldiff.analysis.model_error import (
    HELD_SEED,
    LEVELS,
    LevelErrors,
    depth_profiles,
    level_steps,
    level_summaries,
    motion_level_errors,
)
from globaldiff.cli.train import train
from globaldiff.kinematics import Skeleton
from globaldiff.report import holm_adjust
from globaldiff.representation import MotionRepresentation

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


REST = Skeleton.smplx().rest_joints.double()  # (55, 3), the built-in neutral body


def _below(joint: int) -> list[int]:
    """The joints whose path to the root passes through ``joint`` (not ``joint`` itself)."""
    parents = Skeleton.smplx().parents

    def ancestors(j):
        while j > 0:
            j = parents[j]
            yield j

    return [j for j in range(55) if joint in ancestors(j)]


def _frames(kind: str, poses: torch.Tensor) -> torch.Tensor:
    """Raw frames ``(1, T, 333)`` of local axis-angle ``poses`` ``(T, 165)``, root at the origin."""
    translation = torch.zeros(poses.shape[0], 3, dtype=torch.float64)
    return MotionRepresentation(kind).from_axis_angle(poses, translation)[None]


@pytest.mark.parametrize("kind", ["global", "local"])
def test_level_errors_of_a_turned_leaf_joint(kind):
    """A leaf joint (the jaw) turned by theta about its own z axis moves no joint and no bone, so
    only its anchors and rotation see it: the +-x and +-y anchors move 2 d sin(theta / 2), the +-z
    ones not at all, and the means run over the 55 joints."""
    theta, distance = 0.3, 0.05
    rest = REST[None]
    still = torch.zeros(10, 165, dtype=torch.float64)
    turned = still.clone()
    turned[:, 22 * 3 + 2] = theta  # the jaw (a leaf; every parent at identity)
    representation = MotionRepresentation(kind)
    errors = motion_level_errors(
        _frames(kind, still), _frames(kind, turned), rest, representation, seed_frames=2
    )
    np.testing.assert_allclose(errors.joints_m, 0.0, atol=1e-12)
    np.testing.assert_allclose(errors.angular_l1, 0.0, atol=1e-12)
    np.testing.assert_allclose(errors.rotation_deg, np.degrees(theta) / 55, rtol=1e-9)
    anchor = 4 / 6 * 2 * distance * np.sin(theta / 2) / 55
    np.testing.assert_allclose(errors.anchors_m, anchor, rtol=1e-9)
    same = motion_level_errors(_frames(kind, turned), _frames(kind, turned), rest, representation)
    assert all(same.level(name) == pytest.approx(0.0, abs=1e-12) for name, _, _ in LEVELS)


def test_a_turned_elbow_moves_its_chain_and_bones():
    """Turning an elbow moves the joints below it (positions), and the forearm's and hand's bones
    (cosines), in both representations alike: the errors are the motion's, not the encoding's."""
    rest = REST[None]
    still = torch.zeros(6, 165, dtype=torch.float64)
    turned = still.clone()
    turned[:, 18 * 3 + 1] = 0.5  # the left elbow
    found = {
        kind: motion_level_errors(
            _frames(kind, still), _frames(kind, turned), rest, MotionRepresentation(kind)
        )
        for kind in ("global", "local")
    }
    below = _below(18)
    for errors in found.values():
        assert errors.angular_l1 > 0 and errors.anchors_m > 0
        assert (errors.joints_m[below] > 0.01).all()
        assert np.count_nonzero(errors.joints_m > 1e-9) == len(below)
    for name, _, _ in LEVELS:
        np.testing.assert_allclose(
            found["global"].level(name), found["local"].level(name), rtol=1e-9
        )


def test_level_summaries_mean_and_t_interval_over_checkpoints():
    rest = REST[None]
    still = torch.zeros(4, 165, dtype=torch.float64)
    representation = MotionRepresentation("global")
    runs = []
    for angle in (0.1, 0.2, 0.4):
        turned = still.clone()
        turned[:, 22 * 3 + 2] = angle
        made = _frames("global", turned)
        runs.append(motion_level_errors(_frames("global", still), made, rest, representation))
    summaries = level_summaries({"jaw": runs})
    assert [s.level for s in summaries] == [name for _, name, _ in LEVELS]
    rotation = next(s for s in summaries if s.level == "global rotation")
    values = np.degrees([0.1, 0.2, 0.4]) / 55
    np.testing.assert_allclose(rotation.values, values, rtol=1e-9)
    half = stats.t.ppf(0.975, 2) * values.std(ddof=1) / np.sqrt(3)
    np.testing.assert_allclose(
        [rotation.low, rotation.high], values.mean() + np.array([-half, half])
    )
    assert rotation.unit == "deg"


def _level_errors(joint_m: float, anchor_m: float, cosine: float, degrees: float) -> LevelErrors:
    return LevelErrors(np.full(55, joint_m), anchor_m, cosine, degrees)


def test_level_steps_are_welch_intervals_holm_adjusted():
    """Each label against the one above, in the given order, at every level: the difference of
    the checkpoints' means, Welch's interval and p, Holm over all steps and levels; the held
    seed is no step, and a one-checkpoint label gives the difference alone."""
    errors = {
        "local": [_level_errors(0.066, 0.067, 0.077, 14.9), _level_errors(0.065, 0.066, 0.078, 15.2),
                  _level_errors(0.067, 0.068, 0.076, 14.6)],
        "global + L_j": [_level_errors(0.058, 0.059, 0.082, 12.9),
                         _level_errors(0.057, 0.058, 0.083, 13.1),
                         _level_errors(0.059, 0.060, 0.081, 12.7)],
        "global + L_j + L_s": [_level_errors(0.058, 0.059, 0.078, 12.4),
                               _level_errors(0.057, 0.058, 0.075, 12.1),
                               _level_errors(0.059, 0.060, 0.077, 12.7)],
        "one seed": [_level_errors(0.06, 0.061, 0.08, 13.0)],
        HELD_SEED: [_level_errors(0.069, 0.070, 0.084, 12.7)],
    }  # fmt: skip
    steps = level_steps(level_summaries(errors))
    pairs = [("global + L_j", "local"), ("global + L_j + L_s", "global + L_j"),
             ("one seed", "global + L_j + L_s")]  # fmt: skip
    assert [(s.label, s.previous) for s in steps] == [p for p in pairs for _ in LEVELS]
    assert [s.level for s in steps[:4]] == [name for _, name, _ in LEVELS]
    tested = [s for s in steps if s.p is not None]
    assert len(tested) == 8  # the one-seed step has no test
    for step in tested:
        field = next(f for f, name, _ in LEVELS if name == step.level)
        a = [run.level(field) for run in errors[step.label]]
        b = [run.level(field) for run in errors[step.previous]]
        result = stats.ttest_ind(a, b, equal_var=False)
        np.testing.assert_allclose(step.delta, np.mean(a) - np.mean(b), atol=1e-12)
        np.testing.assert_allclose(
            [step.low, step.high, step.p], [*result.confidence_interval(0.95), result.pvalue]
        )
    np.testing.assert_allclose([s.p_holm for s in tested], holm_adjust([s.p for s in tested]))
    cosine = next(
        s for s in steps if s.label == "global + L_j + L_s" and s.level == "bone-pair cosine"
    )
    assert cosine.high < 0  # L_s lowered its own level's error here, beyond the interval
    single = [s for s in steps if s.label == "one seed"]
    assert all(s.low is None and s.p is None and s.p_holm is None for s in single)
    np.testing.assert_allclose(single[-1].delta, 13.0 - np.mean([12.4, 12.1, 12.7]))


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
    with open(out / "model_error_levels.csv") as handle:
        levels = {(r["label"], r["level"]): r for r in csv.DictReader(handle)}
    names = [name for _, name, _ in LEVELS]
    assert set(levels) == {(label, name) for label in ("local", "global", "seed held still")
                           for name in names}  # fmt: skip
    assert levels[("global", "global rotation")]["checkpoints"] == "2"
    assert all(float(r["mean"]) > 0 for r in levels.values())
    # the same windows as the depth profile: its joint mean over the 55 joints
    with open(out / "model_error_joints.csv") as handle:
        joints = [float(r["error_m"]) for r in csv.DictReader(handle) if r["label"] == "local"]
    np.testing.assert_allclose(
        float(levels[("local", "joint position")]["mean"]), np.mean(joints), rtol=1e-4
    )
    with open(out / "model_error_level_steps.csv") as handle:
        level_steps_rows = list(csv.DictReader(handle))
    # one step (global against local) at each level; local has one checkpoint: no interval
    assert [(r["label"], r["previous"], r["level"]) for r in level_steps_rows] == [
        ("global", "local", name) for name in names
    ]
    assert all(r["ci_low"] == "" and r["p"] == "" and r["delta"] != "" for r in level_steps_rows)


def test_a_missing_checkpoint_is_one_clear_error(tmp_path, capsys):
    from globaldiff.cli.analyze import main

    assert main(["model-error-depth", "--checkpoint", f"x={tmp_path}/none.ckpt",
                 "--out", str(tmp_path)]) == 2  # fmt: skip
    assert "no checkpoint at" in capsys.readouterr().out
