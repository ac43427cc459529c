"""Lightning DDP under Hydra, made correct for single runs *and* multiruns.

Out of the box a ``--multirun`` with ``strategy=ddp`` goes wrong in three ways (measured in
``../shared/notes/environment.md``):

1. Lightning relaunches each child rank with the parent's whole ``sys.argv``, so a child of a sweep
   job re-runs the *sweep* (``-m`` and the value lists), into ``hydra.run.dir`` rather than the
   job's own output directory;
2. the parent keeps ``LOCAL_RANK`` and friends in its environment after its first job, so later
   jobs think they are children and never launch their own;
3. the process group of job 1 is reused by job 2, which then trains one process on half the data
   and exits 0.

:func:`prepare_job` (at the start of every job) and :func:`finish_job` (at the end) fix all three:
children are relaunched with the job's own overrides into the job's output directory, a process
that was not launched as a child starts with a clean environment, and the process group is
destroyed after each job.

:func:`run_stamp` (the ``${run_stamp:...}`` of ``hydra.run.dir``) gives every process of one
multi-node launch the same run directory without ``hydra.run.dir``: each process resolves Hydra's
config itself, and a clock read per process can differ across machines (skew, a second
boundary).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

__all__ = [
    "finish_job",
    "is_ddp_child",
    "prepare_job",
    "rank_zero",
    "register_resolvers",
    "run_stamp",
]

# Set by the parent in the environment it passes to the children it launches.
_PARENT_ENV = "GLOBALDIFF_DDP_PARENT"
_DIST_ENV = ("LOCAL_RANK", "NODE_RANK", "WORLD_SIZE", "GLOBAL_RANK", "MASTER_ADDR", "MASTER_PORT")


def is_ddp_child() -> bool:
    """True in a rank that Lightning launched from this machine's job process."""
    return os.environ.get(_PARENT_ENV) == str(os.getppid())


def _launched_externally() -> bool:
    """torchrun, SLURM (srun) or another launcher started every rank itself."""
    return "TORCHELASTIC_RUN_ID" in os.environ or "SLURM_PROCID" in os.environ


def rank_zero() -> bool:
    """Whether this process is global rank 0 (before or after the process group exists)."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank() == 0
    for key in ("RANK", "GLOBAL_RANK", "SLURM_PROCID"):
        if key in os.environ:
            return int(os.environ[key]) == 0
    return int(os.environ.get("LOCAL_RANK", 0)) == 0 and int(os.environ.get("NODE_RANK", 0)) == 0


# How long the other ranks wait for rank 0's stamp (rank 0 sets it as soon as Hydra starts).
_STAMP_TIMEOUT_S = 600


def run_stamp(pattern: str = "%Y-%m-%d_%H-%M-%S") -> str:
    """This launch's time stamp, the same in every process of it.

    - under ``srun`` (``SLURM_PROCID`` set): ``slurm-<SLURM_JOB_ID>[.<SLURM_STEP_ID>]``, which
      a requeued job keeps, so ``ckpt_path=last`` finds its checkpoint without ``hydra.run.dir``;
    - under ``torchrun`` with several processes: global rank 0's clock, passed to the others
      through torchrun's own store (the TCP store at ``MASTER_ADDR:MASTER_PORT`` that its agents
      share), so clock skew between nodes cannot split the run;
    - otherwise: this process's clock (a single process, or ranks that Lightning launches itself
      and passes the directory to).
    """
    from datetime import datetime

    env = os.environ
    if "SLURM_PROCID" in env and "SLURM_JOB_ID" in env:
        step = env.get("SLURM_STEP_ID")
        return f"slurm-{env['SLURM_JOB_ID']}" + (f".{step}" if step else "")
    if "TORCHELASTIC_RUN_ID" in env and int(env.get("WORLD_SIZE", "1")) > 1:
        if env.get("TORCHELASTIC_USE_AGENT_STORE", "").lower() == "true":
            return _stamp_from_rank_zero(pattern)
        if env["TORCHELASTIC_RUN_ID"] != "none":
            return f"torchrun-{env['TORCHELASTIC_RUN_ID']}"
        import warnings

        warnings.warn(
            "torchrun without its agent store or an --rdzv-id: each node names the run directory "
            "from its own clock. Pass hydra.run.dir=<shared path> so that all nodes agree.",
            stacklevel=2,
        )
    return datetime.now().strftime(pattern)


def _stamp_from_rank_zero(pattern: str) -> str:
    from datetime import datetime, timedelta

    import torch.distributed as dist

    env = os.environ
    store = dist.TCPStore(
        env["MASTER_ADDR"], int(env["MASTER_PORT"]), is_master=False,
        timeout=timedelta(seconds=_STAMP_TIMEOUT_S),
    )  # fmt: skip
    # one key per launch attempt: a restarted attempt (--max-restarts) gets its own stamp
    key = f"globaldiff/run_stamp/{env['TORCHELASTIC_RUN_ID']}/{env.get('TORCHELASTIC_RESTART_COUNT', '0')}"
    if int(env.get("RANK", "0")) == 0:
        store.set(key, datetime.now().strftime(pattern))
    return store.get(key).decode()


def register_resolvers() -> None:
    """``${run_stamp:pattern}`` for the configs (idempotent)."""
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("run_stamp"):
        OmegaConf.register_new_resolver("run_stamp", run_stamp, use_cache=True)


def _job_subprocess_cmd(local_rank: int) -> tuple[Sequence[str], str]:
    """The command that relaunches rank ``local_rank`` of *this job*: the job's own overrides,
    into its own output directory (Lightning's version passes the sweep's argv and run.dir)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.utils import get_original_cwd

    import __main__

    hydra_cfg = HydraConfig.get()
    if __main__.__spec__ is None:
        command = [sys.executable, os.path.abspath(sys.argv[0])]
    else:
        command = [sys.executable, "-m", __main__.__spec__.name]
    command += list(hydra_cfg.overrides.task)
    command += [
        f"hydra.run.dir={hydra_cfg.runtime.output_dir}",
        f"hydra.job.name=train_ddp_process_{local_rank}",
        "hydra.output_subdir=null",
    ]
    return command, get_original_cwd()


def prepare_job() -> None:
    """Call at the start of every job, before any Trainer exists (see the module docstring)."""
    if not is_ddp_child() and not _launched_externally():
        for key in _DIST_ENV:
            os.environ.pop(key, None)
        os.environ[_PARENT_ENV] = str(os.getpid())  # inherited by the ranks Lightning launches
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return
    import lightning.fabric.strategies.launchers.subprocess_script as fabric_launcher
    import lightning.pytorch.strategies.launchers.subprocess_script as pytorch_launcher

    for module in (fabric_launcher, pytorch_launcher):
        module._hydra_subprocess_cmd = _job_subprocess_cmd


def finish_job() -> None:
    """Call at the end of every job: destroy the process group so the next job makes its own."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()
