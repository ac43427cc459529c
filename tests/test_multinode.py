"""Multi-node and SLURM on one machine: two torchrun "nodes" over the loopback interface (gloo), the
same job under a SLURM environment as srun sets it, the submitit launcher and a simulated requeue.

Every process runs ``python -m globaldiff.cli.train`` as a user would. No hydra.run.dir is given
to the 2-node run: the nodes must agree on the run directory by construction, also with clocks an
hour apart (one node's clock is shifted by a sitecustomize module).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from .configs import FAST

PROJECT = Path(__file__).resolve().parents[1]

# Two nodes of one CPU process each, gloo, full precision (trainer=multinode inherits bf16 and
# accelerator=gpu from trainer=gpu).
MULTINODE = [
    "trainer=multinode", "trainer.num_nodes=2", "trainer.devices=1", "trainer.accelerator=cpu",
    "trainer.precision=32-true", "print_config=false",
    "+callbacks.coverage._target_=globaldiff.lightning.coverage.TrainingCoverage",
]  # fmt: skip
QUICK = [*FAST, "task.render_clip=false", "trainer.max_steps=6", "trainer.val_check_interval=3"]

CLOCK_SHIFT = """
import datetime as _datetime
import os as _os

_real = _datetime.datetime
_offset = _datetime.timedelta(seconds=float(_os.environ["TEST_CLOCK_OFFSET_S"]))


class _Shifted(_real):
    @classmethod
    def now(cls, tz=None):
        return _real.now(tz) + _offset


_datetime.datetime = _Shifted
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(root: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SLURM_", "TORCHELASTIC_"))}
    for key in ("LOCAL_RANK", "RANK", "WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT", "WANDB_SERVICE"):
        env.pop(key, None)
    return {**env, "GLOBALDIFF_ROOT": str(root), "WANDB_MODE": "offline", **extra}


def _wait_all(processes: list[subprocess.Popen], timeout: float) -> list[str]:
    deadline = time.monotonic() + timeout
    outputs = []
    for process in processes:
        try:
            out, _ = process.communicate(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            for p in processes:
                p.kill()
            pytest.fail("the nodes did not finish in time")
        outputs.append(out)
    for process, out in zip(processes, outputs, strict=True):
        assert process.returncode == 0, out[-4000:]
    return outputs


def _one_run_directory(root: Path, task: str) -> Path:
    runs = [p for p in (root / "outputs" / "runs" / task).iterdir() if p.is_dir()]
    assert len(runs) == 1, runs  # one directory for the two nodes
    return runs[0]


def _assert_two_ranks_over_all_data(run_dir: Path) -> list[dict]:
    ranks = [json.loads(p.read_text()) for p in sorted((run_dir / "coverage").glob("rank*.json"))]
    assert [r["rank"] for r in ranks] == [0, 1]  # distinct global ranks
    assert all(r["world_size"] == 2 for r in ranks)
    assert ranks[0]["pid"] != ranks[1]["pid"]
    seen = set(ranks[0]["indices"]) | set(ranks[1]["indices"])
    assert seen == set(range(ranks[0]["dataset_size"]))  # the samplers cover every window
    return ranks


@pytest.mark.slow  # two torchrun nodes, ~50 s (the environment: test_slurm_environment_...)
def test_two_torchrun_nodes_on_localhost_share_one_run_directory(tmp_path):
    """The quickstart on 2 nodes x 1 process, node 1's clock an hour ahead, no hydra.run.dir."""
    shifted = tmp_path / "clock"
    shifted.mkdir()
    (shifted / "sitecustomize.py").write_text(CLOCK_SHIFT)
    port = _free_port()
    nodes = []
    for node in (0, 1):
        extra = {}
        if node == 1:
            extra = {"PYTHONPATH": os.pathsep.join([str(shifted), os.environ.get("PYTHONPATH", "")]),
                     "TEST_CLOCK_OFFSET_S": "3600"}  # fmt: skip
        nodes.append(
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "torch.distributed.run",
                    "--nnodes=2",
                    "--nproc-per-node=1",
                    f"--node-rank={node}",
                    "--master-addr=127.0.0.1",
                    f"--master-port={port}",
                    "-m",
                    "globaldiff.cli.train",
                    "task=quickstart",
                    *MULTINODE,
                    *QUICK,
                ],
                cwd=tmp_path,
                env=_env(tmp_path, **extra),
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
        )
    outputs = _wait_all(nodes, timeout=300)
    run_dir = _one_run_directory(tmp_path, "quickstart")
    ranks = _assert_two_ranks_over_all_data(run_dir)
    # one of each, written by global rank 0 only
    assert len(list(run_dir.rglob("last.ckpt"))) == 1
    assert torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 6
    assert len(list(run_dir.rglob("metrics.csv"))) == 1
    assert len(list(run_dir.rglob("results.json"))) == 1
    record = json.loads((run_dir / "results.json").read_text())
    assert record["training"] == {
        "world_size": 2, "num_nodes": 2, "global_rank": 0, "pid": ranks[0]["pid"],
        "cluster_environment": "TorchElasticEnvironment",
    }  # fmt: skip
    # the VAE and the evaluator were built once, by one node, and reused by the other
    log = "".join(outputs).splitlines()
    for task in ("vae", "evaluator"):
        assert sum(f"pretraining the {task} once" in line for line in log) == 1, task
        assert sum(f"reusing the pretrained {task}" in line for line in log) == 1, task
        assert len(list(tmp_path.rglob(f"pretrained/{task}-*/checkpoints/last.ckpt"))) == 1


def _slurm_env(root: Path, procid: int, port: int, job_id: str = "4242") -> dict[str, str]:
    """What srun sets for task ``procid`` of a 2-node x 1-task step (plus MASTER_PORT: Lightning
    would derive one from the job id)."""
    return _env(
        root,
        SLURM_JOB_ID=job_id, SLURM_JOBID=job_id, SLURM_STEP_ID="0", SLURM_JOB_NAME="globaldiff",
        SLURM_NTASKS="2", SLURM_NTASKS_PER_NODE="1", SLURM_NNODES="2", SLURM_JOB_NUM_NODES="2",
        SLURM_PROCID=str(procid), SLURM_LOCALID="0", SLURM_NODEID=str(procid),
        SLURM_NODELIST="localhost", SLURM_JOB_NODELIST="localhost", SLURM_STEP_NUM_TASKS="2",
        SLURM_CPUS_ON_NODE="1", MASTER_PORT=str(port),
    )  # fmt: skip


def test_slurm_environment_two_tasks_ranks_and_finish(tmp_path):
    """Lightning's SLURMEnvironment takes over from the SLURM_* variables: 2 nodes x 1 task."""
    port = _free_port()
    tasks = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "globaldiff.cli.train",
                "task=vae",
                *MULTINODE,
                *FAST,
                "trainer.max_steps=5",
                "trainer.max_epochs=-1",
            ],
            cwd=tmp_path,
            env=_slurm_env(tmp_path, procid, port),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for procid in (0, 1)
    ]
    _wait_all(tasks, timeout=300)
    run_dir = _one_run_directory(tmp_path, "vae")
    assert run_dir.name == "slurm-4242.0"  # named from the job, so a requeue finds it again
    ranks = _assert_two_ranks_over_all_data(run_dir)
    assert torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 5
    finished = json.loads((run_dir / "finished.json").read_text())
    assert finished["training"]["world_size"] == 2 and finished["training"]["num_nodes"] == 2
    assert finished["training"]["pid"] == ranks[0]["pid"]  # written by global rank 0
    assert finished["training"]["cluster_environment"] == "SLURMEnvironment"


@pytest.mark.slow
def test_submitit_local_sweep_one_directory_and_result_per_job(tmp_path):
    sweep = tmp_path / "sweep"
    done = subprocess.run(
        [sys.executable, "-m", "globaldiff.cli.train", "-m", "hydra/launcher=submitit_local",
         "hydra.launcher.timeout_min=20", "task=vae", "seed=0,1", f"hydra.sweep.dir={sweep}",
         "print_config=false", *FAST],
        cwd=tmp_path, env=_env(tmp_path), capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    for job in ("0", "1"):
        finished = json.loads((sweep / job / "finished.json").read_text())
        assert finished["result"]["run_dir"] == str(sweep / job)
        assert (sweep / job / "checkpoints" / "last.ckpt").is_file()
    configs = [
        json.loads(json.loads((sweep / j / "finished.json").read_text())["config"]) for j in "01"
    ]
    assert [c["seed"] for c in configs] == [0, 1]  # each job ran its own override


def _rows(run_dir: Path) -> list[int]:
    from globaldiff.tracking import read_metrics_rows

    path = run_dir / "metrics.csv"
    if not path.is_file():
        return []
    return [int(r["step"]) for r in read_metrics_rows(path)[1] if r.get("train/loss")]


@pytest.mark.slow  # ~30 s (save on SIGTERM and exit 143: tests/test_faults.py)
def test_preemption_signal_saves_last_ckpt_and_the_requeued_job_resumes(tmp_path):
    """A SLURM-style job gets USR2 (the launcher's preemption signal) mid-training: it saves
    last.ckpt at that step and ends; requeued (same job id, same command, ckpt_path=last, no
    hydra.run.dir) it resumes in the same directory, finishes, and its history is whole."""
    from .test_resume_history import _assert_continuous_csv

    env = _slurm_env(tmp_path, 0, _free_port(), job_id="777")
    env |= {"SLURM_NTASKS": "1", "SLURM_NNODES": "1", "SLURM_JOB_NUM_NODES": "1",
            "SLURM_STEP_NUM_TASKS": "1"}  # fmt: skip
    command = [
        sys.executable, "-m", "globaldiff.cli.train", "task=vae", "model=small",
        "trainer.max_steps=60", "trainer.max_epochs=-1", "trainer.val_check_interval=40",
        # every step logged: the row of the step the signal saves at must survive the exit
        "+trainer.limit_val_batches=1", "trainer.log_every_n_steps=1", "data.batch_size=8",
        "data.synthetic.eval_minutes=1.0", "trainer.enable_progress_bar=false",
        "print_config=false", "callbacks.last_checkpoint.every_n_steps=50", "ckpt_path=last",
    ]  # fmt: skip
    run_dir = tmp_path / "outputs" / "runs" / "vae" / "slurm-777.0"
    job = subprocess.Popen(
        command, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 300
    while not any(s >= 14 for s in _rows(run_dir)):
        assert job.poll() is None, job.communicate()[0][-3000:]
        assert time.monotonic() < deadline, "the job did not reach step 15"
        time.sleep(0.1)
    seen = max(_rows(run_dir))
    job.send_signal(signal.SIGUSR2)
    out, _ = job.communicate(timeout=120)
    assert job.returncode == -signal.SIGUSR2, out[-3000:]  # the signal's own action, after saving
    saved = torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=False)["global_step"]
    assert seen < saved < 40  # the step in progress, not a periodic or validation save
    assert f"SIGUSR2: saved {run_dir / 'checkpoints' / 'last.ckpt'} at step {saved}" in out

    requeued = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True,
                              timeout=600)  # fmt: skip
    assert requeued.returncode == 0, requeued.stdout[-3000:] + requeued.stderr[-3000:]
    assert (
        f"resuming from {run_dir / 'checkpoints' / 'last.ckpt'}"
        in requeued.stderr + requeued.stdout
    )
    assert (
        torch.load(run_dir / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 60
    )
    _assert_continuous_csv(run_dir, 60, 1)


@pytest.mark.slow
def test_submitit_local_requeues_a_preempted_job_which_resumes(tmp_path):
    """USR2 to a job of hydra/launcher=submitit_local: last.ckpt at that step, submitit's own
    checkpoint-and-requeue, and the requeued job resumes (ckpt_path=last) to a whole history."""
    from .test_resume_history import _assert_continuous_csv

    sweep = tmp_path / "sweep"
    launcher = subprocess.Popen(
        [sys.executable, "-m", "globaldiff.cli.train", "-m", "hydra/launcher=submitit_local",
         "hydra.launcher.timeout_min=20", f"hydra.sweep.dir={sweep}", "task=vae", "model=small",
         "trainer.max_steps=60", "trainer.max_epochs=-1", "trainer.val_check_interval=40",
         "+trainer.limit_val_batches=1", "trainer.log_every_n_steps=1", "data.batch_size=8",
         "data.synthetic.eval_minutes=1.0", "trainer.enable_progress_bar=false",
         "print_config=false", "callbacks.last_checkpoint.every_n_steps=50", "ckpt_path=last",
         "+callbacks.coverage._target_=globaldiff.lightning.coverage.TrainingCoverage"],
        cwd=tmp_path, env=_env(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True,
    )  # fmt: skip
    job = sweep / "0"
    deadline = time.monotonic() + 300
    while not any(s >= 14 for s in _rows(job)):
        assert launcher.poll() is None, launcher.communicate()[0][-3000:]
        assert time.monotonic() < deadline, "the job did not reach step 15"
        time.sleep(0.1)
    pid = json.loads((job / "coverage" / "rank0.json").read_text())["pid"]
    os.kill(pid, signal.SIGUSR2)  # what submitit (and SLURM, through it) sends before a timeout
    out, _ = launcher.communicate(timeout=600)
    assert launcher.returncode == 0, out[-3000:]
    logs = "".join(p.read_text() for p in sweep.glob(".submitit/*/*_log.out"))
    assert "SIGUSR2: saved" in logs and "Requeued job" in logs
    assert "resuming from" in logs
    assert torch.load(job / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 60
    _assert_continuous_csv(job, 60, 1)
    assert (job / "finished.json").is_file()
