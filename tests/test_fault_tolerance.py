"""Fault tolerance: kill -9 in training and in preprocessing, never a half-written file, and
the same seed giving the same numbers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from globaldiff.cli.train import train

from .configs import FAST, compose_config


def _wait_for(predicate, timeout: float, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        if process.poll() is not None:
            out, err = process.communicate()
            pytest.fail(f"the run ended before it could be killed:\n{out[-2000:]}{err[-2000:]}")
        time.sleep(0.2)
    process.kill()
    pytest.fail("timed out waiting for the run")


def _step_of(path: Path) -> int:
    try:
        return int(torch.load(path, map_location="cpu", weights_only=False)["global_step"])
    except (FileNotFoundError, EOFError, RuntimeError):
        return -1


@pytest.mark.slow  # ~45 s (kill -9 during preprocessing stays in the default suite)
def test_kill_9_during_training_then_resume_finishes(tmp_path):
    run_dir = tmp_path / "run"
    command = [
        sys.executable, "-m", "globaldiff.cli.train", "task=generator", "loss.latent=0",
        "trainer.max_steps=60", "trainer.max_epochs=100", "trainer.val_check_interval=5",
        "trainer.check_val_every_n_epoch=1",
        "+trainer.limit_val_batches=1", "data.batch_size=8", "trainer.enable_progress_bar=false",
        "print_config=false", f"hydra.run.dir={run_dir}", "ckpt_path=last",
    ]  # fmt: skip
    env = {**os.environ, "GLOBALDIFF_ROOT": str(tmp_path)}
    env.pop("LOCAL_RANK", None)
    process = subprocess.Popen(
        command, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, start_new_session=True,
    )  # fmt: skip
    last = run_dir / "checkpoints" / "last.ckpt"
    _wait_for(lambda: last.is_file() and _step_of(last) >= 10, 300, process)
    os.killpg(process.pid, signal.SIGKILL)
    process.communicate()
    killed_at = _step_of(last)
    assert 10 <= killed_at < 60  # the checkpoint is whole: it loads
    done = subprocess.run(
        command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    log = done.stdout + done.stderr
    assert f"resuming from {last}" in log
    assert "`max_steps=60` reached" in log  # the resumed run finished the job
    assert killed_at < _step_of(last) <= 60
    assert not list(last.parent.glob(".*.tmp.ckpt"))  # partial writes of the killed run: gone


def test_kill_9_during_preprocessing_never_leaves_a_readable_partial_cache(tmp_path):
    cache_dir = tmp_path / "cache"
    script = (
        "from globaldiff.data.datamodule import Beat2DataModule\n"
        f"Beat2DataModule(cache_dir={str(cache_dir)!r}, synthetic={{'minutes': 12.0}},"
        " progress=False).prepare_data()\n"
    )
    process = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, start_new_session=True,
    )  # fmt: skip

    def building() -> bool:
        return any(p.name.endswith(".partial") for p in cache_dir.rglob(".*"))

    _wait_for(building, 300, process)
    time.sleep(0.5)  # well inside the build
    os.killpg(process.pid, signal.SIGKILL)
    process.communicate()
    published = [p for p in cache_dir.rglob("meta.json") if ".partial" not in str(p)]
    corpus = [p for p in cache_dir.rglob("train_test_split.csv") if ".partial" not in str(p)]
    # Whatever was published is complete; the cut-off step left only a staging folder.
    assert len(published) + len(corpus) <= 1
    from globaldiff.data.datamodule import Beat2DataModule

    data = Beat2DataModule(cache_dir=str(cache_dir), synthetic={"minutes": 12.0}, progress=False)
    data.prepare_data()
    data.setup("fit")
    assert data.cache is not None and len(data.recordings("train")) > 0
    leftovers = [p for p in cache_dir.rglob(".*.partial")]
    assert not leftovers, leftovers  # the killed builder's staging folder was cleaned up


def test_same_seed_same_numbers(tmp_path):
    overrides = ["task=generator", "loss.latent=0", *FAST]
    first = train(compose_config(tmp_path / "a", overrides))
    second = train(compose_config(tmp_path / "b", overrides))
    assert first["metrics"] == second["metrics"]
    a = torch.load(first["last_ckpt"], weights_only=False)["state_dict"]
    b = torch.load(second["last_ckpt"], weights_only=False)["state_dict"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    other = train(compose_config(tmp_path / "c", [*overrides, "seed=1"]))
    assert other["metrics"]["train/loss"] != first["metrics"]["train/loss"]
