"""``globaldiff-train``: the Hydra app over the config tree that trains every stage.

    globaldiff-train task=vae                                   # pretrain the motion VAE
    globaldiff-train task=generator vae_ckpt_path=.../last.ckpt  # train GlobalDiff
    globaldiff-train model=paper representation=local loss.latent=0 trainer.max_steps=20

The work is :func:`globaldiff.training.train`, a plain function of a composed config; this module
only parses the command line (and re-exports the names older code imported from here).
"""

from __future__ import annotations

import logging

import hydra
from omegaconf import DictConfig

from ..config import CONFIG_DIR, load_config
from ..faults import Fault, write_failure
from ..training import build_module, train
from ..utils.console import quiet_third_party

log = logging.getLogger(__name__)

__all__ = ["CONFIG_DIR", "build_module", "load_config", "main", "train"]


def _in_multirun() -> bool:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def main(cfg: DictConfig) -> float | None:
    from hydra.errors import InstantiationException

    from ..distributed import finish_job, prepare_job, rank_zero

    quiet_third_party()
    prepare_job()
    try:
        result = train(cfg)
    except Fault as fault:  # docs/faults.md: one line, and the fault's exit status
        log.error("%s", fault)
        if _in_multirun():  # the sweeper records the job as failed and runs the others
            raise
        raise SystemExit(fault.exit_status) from fault
    except InstantiationException as error:  # report the user's error, not Hydra's wrapper
        cause = error.__cause__ or error
        if not isinstance(cause, FileNotFoundError | ValueError):
            raise
        log.error("%s", cause)
        raise SystemExit(2) from error
    except (FileNotFoundError, ValueError) as error:
        log.error("%s", error)
        raise SystemExit(2) from error
    except OSError as error:
        failure = write_failure(error)
        if failure is None:
            raise
        log.error("%s", failure)
        raise SystemExit(failure.exit_status) from error
    finally:
        finish_job()
    if rank_zero():  # once per job, not once per DDP process
        log.info("run directory: %s", result["run_dir"])
        if result["last_ckpt"]:
            log.info("last checkpoint: %s", result["last_ckpt"])
    metric = cfg.get("optimized_metric")
    if metric:  # the objective of a sweeper (Optuna)
        if metric not in result["metrics"]:
            raise ValueError(
                f"optimized_metric {metric!r} was not logged; have {sorted(result['metrics'])}"
            )
        return result["metrics"][metric]
    return None


if __name__ == "__main__":
    main()
