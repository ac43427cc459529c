"""Conformance with the BEAT2 literature's metric code, on the real recording in ../shared/data.

The reference figures below were computed OUTSIDE this project by running PantoMatrix's own
``emage_evaltools/mertic.py`` (commit 0bbb03d, classes ``BC`` and ``L1div``) the way
``train_emage_audio.py``'s ``evaluation_fn`` feeds them: ``BC(sigma=0.3, order=7)`` with BEAT2's
``mean_vel_smplxflame_30.npy``, ``load_audio(wav, t_start=2*16000, t_end=int((t-60)/30*16000))``,
``load_motion(positions, t_start=60, t_end=t-60, pose_fps=30)``, ``compute(..., length=t-120)``,
and ``L1div.compute(positions)``. SMPL-X is not on this machine, so the reference positions came
from an independent numpy forward kinematics over speaker 2's SMPL-X rest joints
(``rest_joint_position_by_speaker.mat``) with the root rotation set to identity and zero
translation, as ``get_motion_rep_numpy`` calls SMPL-X (``global_orient=0``, ``transl=0``); that is
the accepted reference here (``docs/metrics.md`` gives the script). Figures:

- the whole recording (1906 frames): BC 0.756041, L1div 13.958115;
- its first 1880 frames (what the official GlobalDiff test script writes for it, ``60 + 52 (n-1)``):
  BC 0.759416, L1div 13.966445;
- without the mean-velocity file the reference warns and divides by the maximum speed: BC 0.131675
  (1906 frames).

Here the ground truth goes through the project's own evaluation path: ``globaldiff-eval
pred_dir=...`` on a folder holding the recording's npz (once as itself, once cut to 1880 frames
under the official script's ``res_`` name), with ``metrics.protocol=beat2``.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from ..conftest import BEAT2_ROOT, REST_JOINTS_MAT

pytestmark = pytest.mark.shared_data

REFERENCE = {1906: {"bc": 0.756041, "l1div": 13.958115}, 1880: {"bc": 0.759416, "l1div": 13.966445}}


def _eval_config(tmp_path, pred_dir, extra=()):
    from ..configs import compose_config

    cfg = compose_config(
        tmp_path,
        [
            "data=beat2_speaker2",
            f"data.root={BEAT2_ROOT}",
            f"data.rest_joints={REST_JOINTS_MAT}",
            "data.progress=false",
            f"pred_dir={pred_dir}",
            "split=test",
            "evaluator_ckpt_path=null",
            *extra,
        ],
        config_name="eval",
    )
    cfg.paths.cache_dir = str(tmp_path / "cache")  # this corpus only
    return cfg


@pytest.fixture(scope="module")
def predictions(tmp_path_factory, beat2_npz, rest_joints_mat):
    """A folder with the recording itself, and one with its first 1880 frames as ``res_<id>``."""
    root = tmp_path_factory.mktemp("conformance")
    whole, cut = root / "whole", root / "cut"
    whole.mkdir()
    cut.mkdir()
    shutil.copy(beat2_npz, whole / beat2_npz.name)
    with np.load(beat2_npz) as npz:
        fields = {k: npz[k] for k in npz.files}
    for key in ("poses", "trans", "expressions"):
        fields[key] = fields[key][:1880]
    np.savez(cut / f"res_{beat2_npz.name}", **fields)
    return root


@pytest.fixture(scope="module")
def scored(predictions, tmp_path_factory):
    from globaldiff.cli.eval import evaluate

    out = {}
    for name in ("whole", "cut"):
        tmp = tmp_path_factory.mktemp(f"eval-{name}")
        out[name] = evaluate(_eval_config(tmp, predictions / name))
    tmp = tmp_path_factory.mktemp("eval-strict")
    out["strict"] = evaluate(_eval_config(tmp, predictions / "whole", ["metrics.protocol=strict"]))
    return out


@pytest.mark.parametrize(("name", "frames"), [("whole", 1906), ("cut", 1880)])
def test_ground_truth_bc_and_l1div_equal_the_reference(scored, name, frames):
    results = scored[name]
    assert results["protocol"] == "beat2"
    assert results["frames_scored"] == {"2_scott_0_1_1": frames}
    assert results["num_frames"] == frames
    for prefix in ("", "gt_"):  # the file scored as a model, and the split's own ground truth
        assert results[f"{prefix}beat_align"] == pytest.approx(REFERENCE[frames]["bc"], abs=1e-3)
        assert results[f"{prefix}diversity"] == pytest.approx(REFERENCE[frames]["l1div"], abs=1e-3)
    # The normaliser is BEAT2's file, found next to the rest-joint table (metrics.mean_speed=auto).
    assert results["mean_speed"].endswith("mean_vel_smplxflame_30.npy")


def test_no_evaluator_means_null_fgd_and_every_other_metric(scored):
    results = scored["whole"]
    assert results["fgd"] is None and results["fgd_ci"] is None and results["fgd_rows"] is None
    assert results["face_mse"] == pytest.approx(0.0, abs=1e-12)  # the recording against itself
    # The same motion through the float32 cache and through the file: equal to float32 precision.
    assert results["jitter"] == pytest.approx(results["gt_jitter"], rel=1e-6)
    assert results["jitter"] > 0 and results["fingertip_jitter"] > results["jitter"]
    lo, hi = results["beat_align_ci"]
    assert lo < results["beat_align"] < hi
    assert results["interval"]["blocks"] == 1906 // 300


def test_strict_protocol_differs_where_documented(scored):
    """strict tests the threshold at the beat's own frame: the same onsets and positions, a
    different set of motion beats, so a different BC; L1div does not depend on the protocol."""
    beat2, strict = scored["whole"], scored["strict"]
    assert strict["protocol"] == "strict"
    assert strict["diversity"] == pytest.approx(beat2["diversity"], rel=1e-12)
    assert abs(strict["beat_align"] - beat2["beat_align"]) > 0.01
