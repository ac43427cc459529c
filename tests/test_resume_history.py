"""A resumed run keeps one continuous history in every tracker: metrics.csv, TensorBoard's event
folder and one wandb run, also when a multirun is killed and rerun (the kill tests are slow)."""

from __future__ import annotations

import csv
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from globaldiff.cli.train import train
from globaldiff.tracking import read_metrics_rows

from .configs import FAST, compose_config

LOG_EVERY = 5


def _train_rows(run_dir: Path) -> list[int]:
    _, rows = read_metrics_rows(run_dir / "metrics.csv")
    return [int(r["step"]) for r in rows if r.get("train/loss")]


def _assert_continuous_csv(run_dir: Path, last_step: int, log_every: int) -> None:
    """Every training row from the first logged step to the last, once, in order, no gap wider than
    the logging interval; validation rows once per step."""
    _, rows = read_metrics_rows(run_dir / "metrics.csv")
    steps = [int(r["step"]) for r in rows]
    assert steps == sorted(steps), steps  # monotone
    train_steps = _train_rows(run_dir)
    assert len(train_steps) == len(set(train_steps)), train_steps  # no step twice
    assert train_steps[0] == log_every - 1 and train_steps[-1] == last_step - 1, train_steps
    assert max(b - a for a, b in itertools.pairwise(train_steps)) <= log_every
    val_steps = [int(r["step"]) for r in rows if r.get("val/loss")]
    assert len(val_steps) == len(set(val_steps)), val_steps


def _tensorboard_steps(folder: Path, tag: str = "train/loss") -> list[tuple[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(folder))  # as TensorBoard reads it: purge_step applied
    accumulator.Reload()
    return [(e.step, e.value) for e in accumulator.Scalars(tag)]


def _wandb_ids(run_dir: Path) -> set[str]:
    return {p.name.rsplit("-", 1)[-1] for p in (run_dir / "wandb").glob("offline-run-*")}


def test_resume_continues_csv_tensorboard_and_wandb(tmp_path, monkeypatch):
    """In process: a run to step 8, then the records a killed run would leave past its checkpoint
    (rows of steps 8-11 and a row torn by the kill, events of steps 8-11), then the resume."""
    from torch.utils.tensorboard import SummaryWriter

    monkeypatch.setenv("WANDB_MODE", "offline")
    overrides = [
        "task=vae", "logger=many", *FAST, "trainer.max_steps=8", "trainer.max_epochs=-1",
        "callbacks.last_checkpoint.every_n_steps=4",
    ]  # fmt: skip
    first = train(compose_config(tmp_path, overrides))
    run_dir = Path(first["run_dir"])
    assert torch.load(first["last_ckpt"], weights_only=False)["global_step"] == 8
    header, rows = read_metrics_rows(run_dir / "metrics.csv")
    assert [int(r["step"]) for r in rows if r.get("train/loss")] == list(range(8))
    with (run_dir / "metrics.csv").open("a", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=header)
        writer.writerows({"step": s, "epoch": 0, "train/loss": -1.0} for s in range(8, 12))
        file.write("0,12,-1.0,")  # torn: no newline
    stale = SummaryWriter(str(run_dir / "tensorboard"))
    for s in range(8, 12):
        stale.add_scalar("train/loss", -1.0, s)
    stale.close()
    wandb_id = json.loads((run_dir / "wandb" / "run_id.json").read_text())["id"]

    resumed = train(
        compose_config(tmp_path, [*overrides, "trainer.max_steps=12", "ckpt_path=last"])
    )
    assert torch.load(resumed["last_ckpt"], weights_only=False)["global_step"] == 12
    _, rows = read_metrics_rows(run_dir / "metrics.csv")
    train_rows = [r for r in rows if r.get("train/loss")]
    assert [int(r["step"]) for r in train_rows] == list(range(12))  # one continuous file
    assert all(float(r["train/loss"]) > 0 for r in train_rows)  # the stale rows are gone
    assert len(list((run_dir / "tensorboard").glob("events.out.tfevents.*"))) == 3
    events = _tensorboard_steps(run_dir / "tensorboard")
    assert [s for s, _ in events] == list(range(12))  # monotone, the purged steps hidden
    assert all(v > 0 for _, v in events)
    assert _wandb_ids(run_dir) == {wandb_id}  # one wandb run, continued
    assert len(list((run_dir / "wandb").glob("offline-run-*"))) == 2

    # Not a resume (no ckpt_path): a new history and a new wandb run, as Lightning does.
    fresh = train(compose_config(tmp_path, overrides))
    assert _train_rows(Path(fresh["run_dir"])) == list(range(8))
    assert len(_wandb_ids(run_dir)) == 2


def test_wandb_rewind_is_asked_only_online(tmp_path, monkeypatch):
    from globaldiff.tracking import wandb_logger

    record = {"id": "abc123", "checkpoints": {"40": 17}}
    (tmp_path / "wandb").mkdir()
    (tmp_path / "wandb" / "run_id.json").write_text(json.dumps(record))
    monkeypatch.delenv("WANDB_MODE", raising=False)
    online = wandb_logger(str(tmp_path), mode="online", rewind=True, project="p")
    online.resume_from(40)
    assert online._wandb_init["resume_from"] == "abc123?_step=17"
    assert "resume" not in online._wandb_init  # wandb takes one of resume / resume_from
    offline = wandb_logger(str(tmp_path), mode="offline", rewind=True, project="p")
    offline.resume_from(40)
    assert offline._wandb_init["id"] == "abc123" and offline._wandb_init["resume"] == "allow"
    assert "resume_from" not in offline._wandb_init
    unknown = wandb_logger(str(tmp_path), mode="online", rewind=True, project="p")
    unknown.resume_from(30)  # no wandb step recorded for that checkpoint: append instead
    assert unknown._wandb_init["resume"] == "allow" and "resume_from" not in unknown._wandb_init


def test_read_metrics_rows_names_a_torn_last_line(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_text("epoch,step,train/loss\n0,0,1.5\n0,1,1.4\n0,2,1.")
    header, rows = read_metrics_rows(path)
    assert header == ["epoch", "step", "train/loss"]
    assert [r["step"] for r in rows] == ["0", "1"]


def test_a_finished_job_is_not_retrained(tmp_path):
    overrides = ["task=vae", *FAST, "ckpt_path=last"]
    first = train(compose_config(tmp_path, overrides))
    last = Path(first["last_ckpt"])
    stamp = last.stat().st_mtime_ns
    again = train(compose_config(tmp_path, overrides))
    assert again == json.loads(json.dumps(first))  # the stored result
    assert last.stat().st_mtime_ns == stamp  # not retrained
    longer = train(compose_config(tmp_path, [*overrides, "trainer.max_steps=6"]))
    assert torch.load(longer["last_ckpt"], weights_only=False)["global_step"] == 6  # resumed


# --- kill -9 in a subprocess, then resume (slow) ------------------------------------------------

MAX_STEPS = 60
KILL_COMMAND = [
    "task=vae", "model=small", f"trainer.max_steps={MAX_STEPS}", "trainer.max_epochs=-1",
    "trainer.val_check_interval=10", "+trainer.limit_val_batches=1",
    f"trainer.log_every_n_steps={LOG_EVERY}", "callbacks.last_checkpoint.every_n_steps=15",
    "data.batch_size=8", "data.synthetic.eval_minutes=1.0", "trainer.enable_progress_bar=false",
    "print_config=false", "logger=many", "ckpt_path=last",
]  # fmt: skip


def _env(tmp_path: Path) -> dict[str, str]:
    env = {**os.environ, "GLOBALDIFF_ROOT": str(tmp_path), "WANDB_MODE": "offline"}
    env.pop("LOCAL_RANK", None)
    # An in-process test's wandb service (WANDB_SERVICE) must not be shared with the subprocesses:
    # the killed run's stream would stay open in it, and its id "in use" for the resumed run.
    env.pop("WANDB_SERVICE", None)
    return env


def _step_of(path: Path) -> int:
    try:
        return int(torch.load(path, map_location="cpu", weights_only=False)["global_step"])
    except (FileNotFoundError, EOFError, RuntimeError):
        return -1


def _start_and_kill(args: list[str], tmp_path: Path, ready) -> None:
    process = subprocess.Popen(
        [sys.executable, "-m", "globaldiff.cli.train", *args], cwd=tmp_path, env=_env(tmp_path),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    deadline = time.monotonic() + 600
    while not ready():
        if process.poll() is not None:
            pytest.fail(
                f"the run ended before it could be killed:\n{process.communicate()[0][-3000:]}"
            )
        if time.monotonic() > deadline:
            os.killpg(process.pid, signal.SIGKILL)
            pytest.fail("timed out waiting for the run")
        time.sleep(0.1)
    os.killpg(process.pid, signal.SIGKILL)
    process.communicate()


def _rerun(args: list[str], tmp_path: Path) -> str:
    done = subprocess.run(
        [sys.executable, "-m", "globaldiff.cli.train", *args], cwd=tmp_path, env=_env(tmp_path),
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done.stdout + done.stderr


def _assert_one_history(run_dir: Path, killed_at: int) -> None:
    assert _step_of(run_dir / "checkpoints" / "last.ckpt") == MAX_STEPS
    _assert_continuous_csv(run_dir, MAX_STEPS, LOG_EVERY)
    events = [s for s, _ in _tensorboard_steps(run_dir / "tensorboard")]
    assert events == sorted(set(events)) and events[-1] == MAX_STEPS - 1
    assert len(list((run_dir / "tensorboard").glob("events.out.tfevents.*"))) == 2
    assert len(_wandb_ids(run_dir)) == 1
    assert len(list((run_dir / "wandb").glob("offline-run-*"))) == 2
    assert 0 < killed_at < MAX_STEPS


@pytest.mark.slow
def test_kill_9_then_resume_leaves_one_history(tmp_path):
    run_dir = tmp_path / "run"
    args = [*KILL_COMMAND, f"hydra.run.dir={run_dir}"]
    last = run_dir / "checkpoints" / "last.ckpt"

    def logged_past_the_checkpoint() -> bool:  # the overlap a resume must not duplicate
        step = _step_of(last)
        return (
            step >= 15
            and (run_dir / "metrics.csv").is_file()
            and any(s >= step for s in _train_rows(run_dir))
        )

    _start_and_kill(args, tmp_path, logged_past_the_checkpoint)
    killed_at = _step_of(last)
    assert max(_train_rows(run_dir)) >= killed_at  # there was an overlap to drop
    log = _rerun(args, tmp_path)
    assert f"resuming from {last}" in log
    _assert_one_history(run_dir, killed_at)


@pytest.mark.slow
def test_killed_multirun_rerun_resumes_the_killed_job_and_skips_the_finished_one(tmp_path):
    sweep = tmp_path / "sweep"
    args = ["-m", *KILL_COMMAND, "seed=0,1", f"hydra.sweep.dir={sweep}"]
    first, second = sweep / "0", sweep / "1"
    _start_and_kill(args, tmp_path, lambda: _step_of(second / "checkpoints" / "last.ckpt") >= 15)
    assert (first / "finished.json").is_file() and not (second / "finished.json").exists()
    killed_at = _step_of(second / "checkpoints" / "last.ckpt")
    stamp = (first / "checkpoints" / "last.ckpt").stat().st_mtime_ns
    log = _rerun(args, tmp_path)
    assert "finished before with this config: not retrained" in log
    assert (first / "checkpoints" / "last.ckpt").stat().st_mtime_ns == stamp
    assert f"resuming from {second / 'checkpoints' / 'last.ckpt'}" in log
    _assert_one_history(second, killed_at)
    assert (second / "finished.json").is_file()
