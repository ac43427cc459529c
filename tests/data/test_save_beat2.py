"""Writing BEAT2 npz files: the reader reads them back exactly; bad arrays write nothing."""

from __future__ import annotations

import numpy as np
import pytest

from globaldiff.data import load_beat2_motion, save_beat2_motion


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    poses, trans = rng.normal(0, 0.3, (12, 165)), rng.normal(0, 1, (12, 3))
    expressions, betas = rng.normal(0, 1, (12, 100)), rng.normal(0, 1, 10)
    path = save_beat2_motion(tmp_path / "m.npz", poses, trans, expressions, betas)
    motion = load_beat2_motion(path)
    np.testing.assert_allclose(motion.poses.reshape(12, -1), poses, rtol=1e-6)
    np.testing.assert_allclose(motion.trans, trans, rtol=1e-6)
    np.testing.assert_allclose(motion.expressions, expressions, rtol=1e-6)
    assert motion.betas.shape == (300,) and np.allclose(motion.betas[:10], betas)
    assert (motion.fps, motion.model, motion.gender) == (30.0, "smplx2020", "neutral")
    defaults = load_beat2_motion(
        save_beat2_motion(tmp_path / "d.npz", poses.reshape(12, 55, 3), trans)
    )
    assert not defaults.expressions.any() and not defaults.betas.any()


@pytest.mark.parametrize(
    ("poses", "trans", "message"),
    [
        (np.zeros((5, 160)), np.zeros((5, 3)), r"\(T, 165\)"),
        (np.zeros((5, 165)), np.zeros((4, 3)), r"trans must be \(5, 3\)"),
        (np.full((5, 165), np.nan), np.zeros((5, 3)), "'poses' contains NaN"),
    ],
)
def test_bad_arrays_write_nothing(tmp_path, poses, trans, message):
    with pytest.raises(ValueError, match=message):
        save_beat2_motion(tmp_path / "m.npz", poses, trans)
    assert not list(tmp_path.iterdir())
