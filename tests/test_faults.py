"""The fault table of docs/faults.md, row by row: a diverged run, damaged checkpoints, failed
writes, signals and two jobs in one folder. Each test names its row."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from globaldiff.faults import (
    CheckpointUnreadable,
    RunFolderBusy,
    TrainingDiverged,
    WriteFailed,
    exit_status,
    write_failure,
)
from globaldiff.training import train
from globaldiff.utils.checkpoint import (
    AtomicCheckpointIO,
    check_checkpoint,
    newest_readable,
    nonfinite_tensors,
)

from .configs import FAST, compose_config

PROJECT_ROOT = Path(__file__).resolve().parents[1]
FAULTS_DOC = PROJECT_ROOT / "docs" / "faults.md"

# A VAE stage of a few steps with a last.ckpt every 2 steps: the cheapest run with checkpoints.
VAE = [
    "task=vae",
    *FAST,
    "trainer.max_steps=8",
    "trainer.max_epochs=10",
    "trainer.val_check_interval=4",
    "callbacks.last_checkpoint.every_n_steps=2",
]


def _step(path: Path) -> int:
    return int(check_checkpoint(path)["global_step"])


def _finite(path: Path) -> bool:
    return not nonfinite_tensors(
        torch.load(path, map_location="cpu", weights_only=False)["state_dict"]
    )


def _no_partial_files(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if ".tmp" in p.name or p.name.endswith(".partial")]


def _cli(tmp_path: Path, overrides: list[str]) -> list[str]:
    return [
        sys.executable, "-m", "globaldiff.cli.train", *overrides, "print_config=false",
        f"paths.cache_dir={tmp_path.parent / 'shared-cache'}",
    ]  # fmt: skip


def _env(tmp_path: Path) -> dict[str, str]:
    env = {**os.environ, "GLOBALDIFF_ROOT": str(tmp_path)}
    for key in ("LOCAL_RANK", "RANK", "WORLD_SIZE", "NODE_RANK"):
        env.pop(key, None)
    return env


# ------------------------------------------------------------------ non-finite losses
def test_nan_loss_stops_the_run_at_its_step_and_keeps_the_last_finite_checkpoint(tmp_path):
    """Row: NaN at step k in one process."""
    cfg = compose_config(tmp_path, [*VAE, "debug=nonfinite", "callbacks.inject_nonfinite.step=5"])
    with pytest.raises(TrainingDiverged) as caught:
        train(cfg)
    fault = caught.value
    assert fault.step == 5
    assert {"loss", "loss_recon"} <= set(fault.terms)
    last = tmp_path / "run" / "checkpoints" / "last.ckpt"
    assert fault.checkpoint == str(last)
    assert _step(last) == 4 and _finite(last)  # the save of step 4, never one after it
    assert "training diverged at step 5: not finite: loss" in str(fault)
    record = json.loads((tmp_path / "run" / "finished.json").read_text())
    assert record["status"] == "diverged" and record["diverged"]["step"] == 5
    assert exit_status(fault) == 3
    # A rerun of the same config with ckpt_path=last does not train it again, and says so.
    cfg = compose_config(tmp_path, [*VAE, "debug=nonfinite", "callbacks.inject_nonfinite.step=5",
                                    "ckpt_path=last"])  # fmt: skip
    with pytest.raises(TrainingDiverged, match="at step 5"):
        train(cfg)


def test_a_deferred_check_reports_the_first_bad_step_and_saves_nothing_after_it(tmp_path):
    """Row: NaN at step k, checked every N steps (the accelerator default)."""
    cfg = compose_config(
        tmp_path,
        [*VAE, "trainer.max_steps=12", "debug=nonfinite", "callbacks.inject_nonfinite.step=5",
         "callbacks.nonfinite.every_n_steps=100"],
    )  # fmt: skip
    with pytest.raises(TrainingDiverged) as caught:
        train(cfg)
    assert caught.value.step == 5  # the first bad step, though the check came later
    last = tmp_path / "run" / "checkpoints" / "last.ckpt"
    assert _step(last) == 4 and _finite(last)


def test_nonfinite_weights_are_never_written_to_a_checkpoint(tmp_path):
    """Row: a weight goes NaN after a step (the loss of that step was finite)."""
    cfg = compose_config(
        tmp_path,
        [*VAE, "debug=nonfinite", "callbacks.inject_nonfinite.step=3",
         "callbacks.inject_nonfinite.where=weights"],
    )  # fmt: skip
    with pytest.raises(TrainingDiverged) as caught:
        train(cfg)
    assert any(term.startswith("weights:") for term in caught.value.terms), caught.value.terms
    folder = tmp_path / "run" / "checkpoints"
    for path in folder.glob("*.ckpt"):
        assert _finite(path), path
    # step 4 was saved before the weight went NaN; the validation's save after it was refused
    assert _step(folder / "last.ckpt") == 4


def test_diverged_pretraining_leaves_nothing_in_the_shared_cache(tmp_path):
    """Row: a pretraining job diverges."""
    from globaldiff.pretrained import pretrained_checkpoint

    cfg = compose_config(tmp_path, ["task=generator", *FAST])
    cfg.pretrain.dir = str(tmp_path / "pretrained")

    def diverging(sub):
        raise TrainingDiverged(3, ["loss"], str(Path(sub.run_dir) / "checkpoints" / "last.ckpt"))

    with pytest.raises(TrainingDiverged) as caught:
        pretrained_checkpoint(cfg, "vae", train_fn=diverging, use_shipped=False)
    assert "pretraining the VAE: training diverged at step 3" in str(caught.value)
    assert "nothing was written into the shared cache" in str(caught.value)
    leftovers = [p for p in (tmp_path / "pretrained").iterdir() if not p.name.endswith(".lock")]
    assert leftovers == []


def test_a_cached_artefact_with_nonfinite_weights_is_refused(tmp_path):
    """Row: a NaN VAE (or evaluator) found in the shared cache."""
    from globaldiff.pretrained import key_digest, pretrained_checkpoint

    cfg = compose_config(tmp_path, ["task=generator", *FAST])
    cfg.pretrain.dir = str(tmp_path / "pretrained")
    name, digest = key_digest(cfg, "vae")
    ckpt = tmp_path / "pretrained" / f"{name}-{digest}" / "checkpoints" / "last.ckpt"
    ckpt.parent.mkdir(parents=True)
    torch.save({"global_step": 7, "state_dict": {"w": torch.tensor([1.0, float("nan")])}}, ckpt)
    with pytest.raises(CheckpointUnreadable, match=r"its weights are not finite \(w\)") as caught:
        pretrained_checkpoint(cfg, "vae", use_shipped=False)
    assert f"delete {ckpt.parent.parent}" in str(caught.value)


def test_nan_on_one_ddp_rank_stops_every_rank_at_that_step(tmp_path):
    """Row: NaN at step k on one rank under trainer=ddp_sim."""
    run_dir = tmp_path / "run"
    done = subprocess.run(
        _cli(tmp_path, [*VAE, "trainer=ddp_sim", "debug=nonfinite",
                        "callbacks.inject_nonfinite.step=3", "callbacks.inject_nonfinite.rank=1",
                        f"hydra.run.dir={run_dir}"]),
        cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True, timeout=400,
    )  # fmt: skip
    out = done.stdout + done.stderr
    assert done.returncode == 3, out[-4000:]
    # every rank stops at step 3: the parent's line and the child's
    assert len(re.findall(r"training diverged at step 3: not finite: loss", out)) == 2, out[-4000:]
    assert "debug: NaN injected" in out
    last = run_dir / "checkpoints" / "last.ckpt"
    assert _step(last) == 2 and _finite(last)
    assert json.loads((run_dir / "finished.json").read_text())["diverged"]["step"] == 3


def test_the_issues_divergence_exits_non_zero_with_one_line(tmp_path):
    """Row: a learning rate that diverges (the issue's command), through globaldiff-train."""
    run_dir = tmp_path / "run"
    done = subprocess.run(
        _cli(tmp_path, ["task=vae", "trainer.max_steps=30", "task.module.optimizer.lr=1e6",
                        "trainer.enable_progress_bar=false", f"hydra.run.dir={run_dir}"]),
        cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True, timeout=400,
    )  # fmt: skip
    out = done.stdout + done.stderr
    assert done.returncode == 3, out[-3000:]
    errors = [line for line in out.splitlines() if "[ERROR]" in line]
    assert len(errors) == 1 and "training diverged at step" in errors[0], out[-3000:]
    assert "Traceback" not in out
    for path in (run_dir / "checkpoints").glob("*.ckpt"):
        assert _finite(path), path


def test_a_diverged_job_of_a_sweep_lets_the_others_run_and_the_sweep_fails(tmp_path):
    """Row: a diverged job in a sweep (Hydra's basic sweeper)."""
    sweep = tmp_path / "sweep"
    done = subprocess.run(
        _cli(tmp_path, ["-m", *VAE, "debug=nonfinite", "callbacks.inject_nonfinite.step=2,1000",
                        f"hydra.sweep.dir={sweep}"]),
        cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True, timeout=400,
    )  # fmt: skip
    out = done.stdout + done.stderr
    assert done.returncode != 0, out[-3000:]
    first = json.loads((sweep / "0" / "finished.json").read_text())
    second = json.loads((sweep / "1" / "finished.json").read_text())
    assert first["status"] == "diverged" and first["diverged"]["step"] == 2
    assert "result" in second and second.get("status") != "diverged"  # it ran, to its end


def test_the_report_lists_a_diverged_job_as_diverged(tmp_path):
    """Row: a diverged job in a sweep."""
    from globaldiff.report import build_report

    for job, status in (("0", None), ("1", "diverged")):
        folder = tmp_path / job
        (folder / ".hydra").mkdir(parents=True)
        record = {"task": "generator", "seed": int(job), "splits": {"test": {"fgd": 1.0}}}
        if status:
            record = {**record, "status": status, "splits": {},
                      "diverged": {"step": 12, "terms": ["loss", "loss_angular"]}}  # fmt: skip
        (folder / "results.json").write_text(json.dumps(record))
    report = build_report(tmp_path)
    notes = " ".join(report.notes)
    assert "1 job(s) diverged" in notes and "`1/` at step 12 (loss, loss_angular)" in notes
    assert "without results.json" not in notes


# ------------------------------------------------------------------ damaged checkpoints
@pytest.fixture(scope="module")
def vae_run(tmp_path_factory) -> Path:
    """A VAE run of 8 steps: last.ckpt (step 8), last-prev.ckpt (step 6), a best one."""
    folder = tmp_path_factory.mktemp("vae-run")
    train(compose_config(folder, VAE))
    return folder / "run"


def _copy_run(run: Path, to: Path) -> Path:
    import shutil

    shutil.copytree(run, to)
    return to


def test_the_previous_last_checkpoint_is_kept_beside_it(vae_run):
    folder = vae_run / "checkpoints"
    assert _step(folder / "last.ckpt") == 8
    assert _step(folder / "last-prev.ckpt") == 6
    assert not _no_partial_files(folder)


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def test_a_truncated_last_ckpt_falls_back_to_the_previous_save(vae_run, tmp_path, caplog):
    """Row: a truncated last.ckpt with ckpt_path=last (the best one gone too: last-prev.ckpt)."""
    run = _copy_run(vae_run, tmp_path / "run")
    _truncate(run / "checkpoints" / "last.ckpt")
    for best in (run / "checkpoints").glob("best-*.ckpt"):
        best.unlink()
    cfg = compose_config(tmp_path, [*VAE, "trainer.max_steps=10", "ckpt_path=last"])
    with caplog.at_level("WARNING"):
        result = train(cfg)
    said = caplog.text
    assert "last.ckpt is unreadable: truncated" in said
    assert "resuming from" in said and "last-prev.ckpt (step 6) instead" in said
    assert _step(Path(result["last_ckpt"])) == 10
    steps = [
        int(row.split(",")[1])
        for row in (run / "metrics.csv").read_text().splitlines()[1:]
        if row.split(",")[1]
    ]
    assert steps == sorted(steps)  # the history was cut at step 6, not repeated
    assert max(steps) == 9


def test_the_fallback_is_the_newest_readable_checkpoint(vae_run, tmp_path):
    """With last.ckpt damaged, the newest readable one wins: the best one of step 8 over
    last-prev.ckpt of step 6."""
    run = _copy_run(vae_run, tmp_path / "run")
    _truncate(run / "checkpoints" / "last.ckpt")
    path, step = newest_readable(run / "checkpoints")
    assert (path.name, step) == ("best-step000008.ckpt", 8)
    (run / "checkpoints" / "last.ckpt").unlink()
    _truncate(path)
    path, step = newest_readable(run / "checkpoints")
    assert (path.name, step) == ("last-prev.ckpt", 6)


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (b"not a checkpoint at all\n", "not a PyTorch checkpoint"),
        (
            b"version https://git-lfs.github.com/spec/v1\noid sha256:ab\nsize 9\n",
            "a Git LFS pointer",
        ),
        ("truncated", "truncated"),
    ],
)
def test_every_checkpoint_setting_names_an_unreadable_file(vae_run, tmp_path, content, reason):
    """Rows: a checkpoint that is not a zip, a truncated one: ckpt_path, vae_ckpt_path,
    evaluator_ckpt_path, globaldiff-eval / -generate."""
    from globaldiff.generation import SpeechToMotion
    from globaldiff.lightning.evaluation import load_evaluator
    from globaldiff.lightning.globaldiff_module import GlobalDiffModule

    bad = tmp_path / "bad.ckpt"
    if content == "truncated":
        bad.write_bytes((vae_run / "checkpoints" / "last.ckpt").read_bytes()[:5000])
    else:
        bad.write_bytes(content)
    with pytest.raises(
        CheckpointUnreadable, match=rf"bad.ckpt is unreadable: {reason}.*ckpt_path="
    ):
        train(compose_config(tmp_path, [*VAE, f"ckpt_path={bad}"]))
    with pytest.raises(
        CheckpointUnreadable, match=rf"is unreadable: {reason}.*evaluator_ckpt_path"
    ):
        load_evaluator(bad)
    with pytest.raises(
        ValueError, match=rf"cannot load .*bad.ckpt as a GlobalDiff generator: {reason}"
    ):
        SpeechToMotion.from_checkpoint(bad)  # globaldiff-generate
    with pytest.raises(CheckpointUnreadable, match=rf"is unreadable: {reason}.*ckpt_path"):
        GlobalDiffModule.load_for_sampling(bad)  # globaldiff-eval, globaldiff-analyze
    module = GlobalDiffModule.__new__(GlobalDiffModule)
    with pytest.raises(CheckpointUnreadable, match=rf"is unreadable: {reason}.*vae_ckpt_path"):
        module._attach_vae(str(bad))


def test_no_readable_checkpoint_at_all_is_one_line(vae_run, tmp_path):
    run = _copy_run(vae_run, tmp_path / "run")
    for path in (run / "checkpoints").glob("*.ckpt"):
        path.write_bytes(b"garbage")
    with pytest.raises(CheckpointUnreadable, match="no checkpoint in it can be read"):
        train(compose_config(tmp_path, [*VAE, "ckpt_path=last"]))
    assert newest_readable(run / "checkpoints") is None


# ------------------------------------------------------------------ failed writes
def _failing_saves(monkeypatch, fail_on: int, error: OSError) -> None:
    """Make the ``fail_on``-th checkpoint write (1-based) raise ``error`` mid-write."""
    from lightning.pytorch.plugins.io import TorchCheckpointIO

    calls = {"n": 0}
    original = TorchCheckpointIO.save_checkpoint

    def save(self, checkpoint, path, storage_options=None):
        calls["n"] += 1
        if calls["n"] == fail_on:
            Path(path).write_bytes(b"half a checkpoint")  # what a full disk leaves
            raise error
        return original(self, checkpoint, path, storage_options)

    monkeypatch.setattr(TorchCheckpointIO, "save_checkpoint", save)


@pytest.mark.parametrize(
    "error",
    [
        OSError(errno.ENOSPC, "No space left on device"),
        PermissionError(errno.EACCES, "Permission denied"),
        OSError(errno.EROFS, "Read-only file system"),
    ],
    ids=["ENOSPC", "EACCES", "EROFS"],
)
def test_a_failed_checkpoint_write_stops_with_one_line_and_keeps_the_previous(
    tmp_path, monkeypatch, error
):
    """Row: ENOSPC (injected), and other write errors, while saving last.ckpt."""
    _failing_saves(monkeypatch, 2, error)
    with pytest.raises(WriteFailed) as caught:
        train(compose_config(tmp_path, VAE))
    folder = tmp_path / "run" / "checkpoints"
    message = str(caught.value)
    assert f"could not write the checkpoint {folder / 'last.ckpt'}" in message
    assert error.strerror in message
    assert "the previous last.ckpt (step 2) is intact" in message
    assert _step(folder / "last.ckpt") == 2
    assert not _no_partial_files(tmp_path / "run")
    assert exit_status(caught.value) == 4


def _mount_tmpfs(folder: Path, size: str) -> bool:
    folder.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
        capture_output=True,
    )
    return done.returncode == 0


@contextlib.contextmanager
def _tmpfs(folder: Path, size: str):
    if os.geteuid() != 0 or not _mount_tmpfs(folder, size):
        pytest.skip("mounting a tmpfs needs root and mount rights here (the injected test runs)")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True)


def test_a_full_disk_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    """Row: ENOSPC on a small tmpfs: the disk fills up after the first save."""
    with _tmpfs(tmp_path / "disk", "64m") as disk:
        from globaldiff.utils import checkpoint as checkpoint_module

        original = checkpoint_module.AtomicCheckpointIO.save_checkpoint
        saves = {"n": 0}

        def save_then_fill(self, checkpoint, path, storage_options=None):
            original(self, checkpoint, path, storage_options)
            saves["n"] += 1
            if saves["n"] == 1:  # fill the disk but for 100 kB
                free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
                with open(disk / "filler", "wb") as handle:
                    handle.truncate(0)
                    handle.write(b"\0" * max(0, free - 100_000))

        monkeypatch.setattr(checkpoint_module.AtomicCheckpointIO, "save_checkpoint", save_then_fill)
        cfg = compose_config(tmp_path, VAE)
        cfg.run_dir = str(disk / "run")
        cfg.callbacks.checkpoint.dirpath = cfg.callbacks.last_checkpoint.dirpath = str(
            disk / "run" / "checkpoints"
        )
        with pytest.raises(OSError) as caught:  # the loggers' last flush may fail after it
            train(cfg)
        reported = write_failure(caught.value)  # what globaldiff-train prints
        assert re.search(
            r"the checkpoint .*No space left on device.*\(step 2\) is intact", str(reported)
        )
        folder = disk / "run" / "checkpoints"
        assert _step(folder / "last.ckpt") == 2
        assert not _no_partial_files(disk / "run")


def test_a_read_only_run_folder_fails_before_training(tmp_path):
    """Row: a read-only run folder (a tmpfs remounted read-only)."""
    with _tmpfs(tmp_path / "ro", "8m") as folder:
        (folder / "run").mkdir()
        subprocess.run(["mount", "-o", "remount,ro", str(folder)], check=True)
        cfg = compose_config(tmp_path, VAE)
        cfg.run_dir = str(folder / "run")
        with pytest.raises(WriteFailed, match=r"could not write the run folder .*Read-only file"):
            train(cfg)


def test_a_read_only_run_folder_injected(tmp_path, monkeypatch):
    """Row: a read-only run folder, where this machine cannot mount one."""
    import globaldiff.utils.io as io_module

    real_open = open

    def read_only(path, *args, **kwargs):
        if str(path).endswith("/run/.lock"):
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(io_module, "open", read_only, raising=False)
    with pytest.raises(WriteFailed, match=r"could not write the run folder .*/run/.lock"):
        train(compose_config(tmp_path, VAE))
    assert not (tmp_path / "run" / "checkpoints").exists()


# ------------------------------------------------------------------ two jobs, signals
def test_a_second_job_in_the_same_run_folder_is_refused(tmp_path):
    """Row: two jobs started in the same run folder at once."""
    from globaldiff.utils.io import file_lock

    run = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys, time; from globaldiff.utils.io import file_lock\n"
         "with file_lock(sys.argv[1], wait=False):\n    print('held', flush=True); time.sleep(60)",
         str(run / ".lock")],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RunFolderBusy, match=rf"is in use by another job \(pid {holder.pid}"):
            train(compose_config(tmp_path, VAE))
        assert exit_status(RunFolderBusy("x")) == 2
    finally:
        holder.kill()
        holder.wait()
    with file_lock(run / ".lock", wait=False):  # the lock died with its process
        pass
    train(compose_config(tmp_path, VAE))  # and the folder trains now


def _wait_for_step(run_dir: Path, process: subprocess.Popen, step: int, timeout: float) -> None:
    metrics = run_dir / "metrics.csv"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            out, err = process.communicate()
            pytest.fail(f"the run ended early:\n{out[-2000:]}\n{err[-2000:]}")
        if metrics.is_file():
            rows = metrics.read_text().splitlines()[1:]
            if any(r.split(",")[1].isdigit() and int(r.split(",")[1]) >= step for r in rows):
                return
        time.sleep(0.2)
    process.kill()
    pytest.fail("timed out waiting for the run to train")


def _default_signals() -> None:
    # A job started in the background by a non-interactive shell (a CI script's `&`) inherits an
    # ignored SIGINT, which the run then rightly keeps ignoring: the test's run gets the default.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_and_sigint_save_last_ckpt_and_exit_non_zero(tmp_path, signum, status):
    """Rows: SIGTERM and SIGINT mid-step."""
    run_dir = tmp_path / "run"
    process = subprocess.Popen(
        _cli(tmp_path, ["task=vae", *FAST, "trainer.max_steps=100000", "trainer.max_epochs=-1",
                        "trainer.val_check_interval=null", "trainer.check_val_every_n_epoch=1000",
                        "callbacks.last_checkpoint.every_n_steps=0",
                        f"hydra.run.dir={run_dir}"]),
        cwd=tmp_path, env=_env(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, preexec_fn=_default_signals,
    )  # fmt: skip
    try:
        _wait_for_step(run_dir, process, 3, 300)
        process.send_signal(signum)
        out, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:  # never leave a training behind
            process.kill()
            process.communicate()
    said = out + err
    assert process.returncode == status, said[-3000:]
    name = signal.Signals(signum).name
    found = re.search(rf"stopped by {name} after saving (\S+) at step (\d+)", said)
    assert found, said[-3000:]
    last = run_dir / "checkpoints" / "last.ckpt"
    assert found.group(1) == str(last) and _step(last) == int(found.group(2)) >= 3
    assert "Traceback" not in said
    assert not (run_dir / "finished.json").exists()


# ------------------------------------------------------------------ the table itself
def test_the_fault_table_lists_a_test_for_every_row():
    text = FAULTS_DOC.read_text()
    table = text.split("## The table", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in table.splitlines() if line.startswith("| ") and "---" not in line]
    rows = rows[1:]  # the header
    assert len(rows) >= 12
    source = Path(__file__).read_text()
    for row in rows:
        tests = re.findall(r"`(test_[a-z0-9_]+)`", row)
        assert tests, f"a row of docs/faults.md names no test: {row}"
        for name in tests:
            assert re.search(rf"def {name}\(", source) or any(
                re.search(rf"def {name}\(", p.read_text())
                for p in Path(__file__).parent.rglob("*.py")
            ), f"docs/faults.md names {name}, which no test defines"


def test_atomic_checkpoint_io_keeps_no_previous_when_asked(tmp_path):
    io = AtomicCheckpointIO(keep_previous=[])
    for step in (1, 2):
        io.save_checkpoint({"global_step": step, "state_dict": {}}, tmp_path / "last.ckpt")
    assert _step(tmp_path / "last.ckpt") == 2
    assert not (tmp_path / "last-prev.ckpt").exists()
