"""Shared fixtures: the real BEAT2 reference data in ../shared/data (skipped cleanly when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]
# GLOBALDIFF_SHARED_DATA points elsewhere when the checkout is not beside shared/.
SHARED_DATA = Path(
    os.environ.get("GLOBALDIFF_SHARED_DATA", PROJECT_ROOT.parent / "shared" / "data")
)
BEAT2_ROOT = SHARED_DATA / "beat2_mini" / "beat_english_v2.0.0"
BEAT2_NPZ = BEAT2_ROOT / "smplxflame_30" / "2_scott_0_1_1.npz"
REST_JOINTS_MAT = SHARED_DATA / "smplx" / "rest_joint_position_by_speaker.mat"


@pytest.fixture(scope="session", autouse=True)
def _temporary_files_under_pytest(tmp_path_factory):
    """Everything the tests and their subprocesses put in the temporary folder (Blender's, whose
    probe leaves with os._exit; torchelastic's; wandb's media and artifact folders) goes into a
    folder of this session's pytest base directory, which pytest prunes, not into /tmp."""
    import tempfile

    folder = str(tmp_path_factory.mktemp("tmpdir"))
    saved = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"], tempfile.tempdir = folder, folder
    yield
    if saved[0] is None:
        os.environ.pop("TMPDIR", None)
    else:
        os.environ["TMPDIR"] = saved[0]
    tempfile.tempdir = saved[1]


def _require(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real BEAT2 reference data not found at {path} (set GLOBALDIFF_SHARED_DATA)")
    return path


@pytest.fixture(scope="session")
def beat2_npz() -> Path:
    return _require(BEAT2_NPZ)


@pytest.fixture(scope="session")
def rest_joints_mat() -> Path:
    return _require(REST_JOINTS_MAT)


@pytest.fixture(scope="session")
def generator_ckpt(tmp_path_factory) -> Path:
    """A generator trained for a few steps on the synthetic corpus (speakers 1-4), through
    ``train(cfg)`` as ``globaldiff-train`` runs it: it records its audio encoder and speakers."""
    from globaldiff.cli.train import train

    from .configs import FAST, compose_config

    folder = tmp_path_factory.mktemp("generator")
    result = train(compose_config(folder, ["task=generator", "loss.latent=0", *FAST]))
    return Path(result["last_ckpt"])


@pytest.fixture(scope="session")
def tiny_multirun(tmp_path_factory) -> Path:
    """A real 4-job ablation multirun (2 rows x 2 seeds, a few steps each) through the command
    line, sharing one pretrained evaluator: what globaldiff-report and the results notebook read."""
    import subprocess
    import sys

    from .configs import FAST

    root = tmp_path_factory.mktemp("multirun")
    sweep = root / "sweep"
    env = {**os.environ, "GLOBALDIFF_ROOT": str(root)}
    env.pop("LOCAL_RANK", None)
    done = subprocess.run(
        [sys.executable, "-m", "globaldiff.cli.train", "-m", "+ablation=local,global_lj",
         "seed=0,1", f"hydra.sweep.dir={sweep}", "print_config=false", *FAST,
         "task.render_clip=false"],  # the clip is tested elsewhere; four would cost a minute
        cwd=root, env=env, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return sweep
