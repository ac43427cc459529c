"""Shared fixtures: the real BEAT2 reference data in ../shared/data (skipped cleanly when absent)."""

from __future__ import annotations

import os
import sys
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


def pytest_configure(config):
    """Under pytest-xdist (``-n N``), each worker gets its share of the processors for torch and
    for the subprocesses it starts: N workers at full width would oversubscribe the cores, and
    OpenMP's waiting threads then cost more than the parallelism gains."""
    workers = os.environ.get("PYTEST_XDIST_WORKER_COUNT")
    if not workers:
        return
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    threads = max(1, (cores or 1) // int(workers))
    for key in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(key, str(threads))
    # torch reads OMP_NUM_THREADS when it is imported; importing it here only for this would add
    # its start-up to every worker of a run that never uses it.
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(int(os.environ["OMP_NUM_THREADS"]))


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


def _built_once(tmp_path_factory, name: str, build) -> Path:
    """``build(folder)`` once per test session, also under pytest-xdist: the first worker to need
    it builds it under a lock in the folder all workers share, the others wait and reuse the path
    it returns (the pattern of pytest-xdist's docs), so no worker trains the same thing again."""
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        return Path(build(tmp_path_factory.mktemp(name)))
    import json
    import shutil

    from filelock import FileLock

    shared = tmp_path_factory.getbasetemp().parent
    record = shared / f"{name}.json"
    with FileLock(str(shared / f"{name}.lock")):
        if not record.is_file():
            folder = shared / name
            shutil.rmtree(folder, ignore_errors=True)  # what a worker that failed left
            folder.mkdir()
            record.write_text(json.dumps(str(build(folder))))
    return Path(json.loads(record.read_text()))


@pytest.fixture(scope="session")
def generator_ckpt(tmp_path_factory) -> Path:
    """A generator trained for a few steps on the synthetic corpus (speakers 1-4), through
    ``train(cfg)`` as ``globaldiff-train`` runs it: it records its audio encoder and speakers."""
    from globaldiff.cli.train import train

    from .configs import FAST, compose_config

    def build(folder: Path) -> Path:
        result = train(compose_config(folder, ["task=generator", "loss.latent=0", *FAST]))
        return Path(result["last_ckpt"])

    return _built_once(tmp_path_factory, "generator", build)


@pytest.fixture(scope="session")
def tiny_multirun(tmp_path_factory) -> Path:
    """A real 4-job ablation multirun (2 rows x 2 seeds, a few steps each) through the command
    line, sharing one pretrained evaluator: what globaldiff-report and the results notebook read."""
    import subprocess

    from .configs import FAST

    def build(root: Path) -> Path:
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

    return _built_once(tmp_path_factory, "multirun", build)
