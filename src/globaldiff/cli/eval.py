"""``globaldiff-eval``: evaluate a generator checkpoint on whole recordings of a split.

    globaldiff-eval ckpt_path=C evaluator_ckpt_path=E split=val|test [trainer=ddp_sim]

Prints a table and writes ``metrics.json`` in the run directory. :func:`evaluate` is the plain
function behind it.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig

from .train import CONFIG_DIR

log = logging.getLogger(__name__)

__all__ = ["evaluate", "main", "print_results", "results_markdown"]


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate ``cfg.ckpt_path`` on ``cfg.split``; returns the metrics (also in ``metrics.json``)."""
    import lightning as L
    from hydra.utils import instantiate

    from ..lightning import GlobalDiffModule
    from ..lightning.evaluation import EvaluationRun, load_mean_speed
    from ..lightning.evaluator_module import EvaluatorModule

    for key, what in (("ckpt_path", "generator"), ("evaluator_ckpt_path", "FGD evaluator")):
        if not Path(cfg[key]).is_file():
            raise FileNotFoundError(f"{what} checkpoint not found: {cfg[key]} ({key}=)")
    if cfg.split not in ("val", "test"):
        raise ValueError(f"split must be val or test, got {cfg.split!r}")
    L.seed_everything(cfg.seed, workers=True)
    generator = GlobalDiffModule.load_from_checkpoint(cfg.ckpt_path, map_location="cpu")
    evaluator = EvaluatorModule.load_from_checkpoint(cfg.evaluator_ckpt_path, map_location="cpu")
    audio = instantiate(cfg.audio)
    data = instantiate(cfg.data, representation=generator.representation.kind, audio=audio)
    data.prepare_data()
    data.setup("test")
    recordings = data.recordings(cfg.split)[: cfg.max_sequences]
    out_path = Path(cfg.run_dir) / "metrics.json"
    run = EvaluationRun(
        generator, evaluator, recordings, out_path, seed=cfg.seed, steps=cfg.steps,
        precision=str(cfg.precision), mean_speed=load_mean_speed(cfg.mean_speed_path),
        face_model_path=cfg.get("face_model_path"),
    )  # fmt: skip
    trainer = instantiate(
        cfg.trainer,
        logger=False,
        enable_checkpointing=False,
        use_distributed_sampler=False,
        default_root_dir=cfg.run_dir,
    )
    trainer.test(run, verbose=False)
    results = dict(run.results, split=cfg.split, ckpt_path=str(cfg.ckpt_path))
    if trainer.global_rank == 0:
        print_results(results)
    return results


def print_results(results: dict[str, Any]) -> None:
    """The paper's table layout: the model, ground truth and the baselines side by side."""
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"{results.get('split', '')}: {results['num_sequences']} sequences, {results['num_frames']} frames"
    )
    for column in ("", "FGD", "BeatAlign", "Diversity", "face MSE", "face LVD"):
        table.add_column(column, justify="right")
    for label, prefix in (
        ("model", ""),
        ("ground truth", "gt_"),
        ("random clip", "random_clip_"),
        ("mean pose", "mean_pose_"),
    ):
        cells = [
            results.get(f"{prefix}{key}")
            for key in ("fgd", "beat_align", "diversity", "face_mse", "face_lvd")
        ]
        table.add_row(label, *("-" if v is None else f"{v:.4f}" for v in cells))
    Console().print(table)


_ROWS = (
    ("model", ""),
    ("ground truth", "gt_"),
    ("random clip", "random_clip_"),
    ("mean pose", "mean_pose_"),
)
_COLUMNS = ("fgd", "beat_align", "diversity", "face_mse", "face_lvd")


def results_markdown(results: dict[str, Any], split: str = "") -> str:
    """The table of :func:`print_results` as Markdown."""
    sequences, frames = (int(results.get(k, 0)) for k in ("num_sequences", "num_frames"))
    lines = [
        f"### {split}: {sequences} sequences, {frames} frames",
        "",
        "| | FGD ↓ | BeatAlign ↑ | Diversity ↑ | face MSE ↓ | face LVD ↓ |",
        "|---|---|---|---|---|---|",
    ]
    for label, prefix in _ROWS:
        cells = [results.get(f"{prefix}{key}") for key in _COLUMNS]
        lines.append(
            f"| {label} | " + " | ".join("-" if v is None else f"{v:.4f}" for v in cells) + " |"
        )
    return "\n".join(lines) + "\n"


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="eval")
def main(cfg: DictConfig) -> None:
    try:
        evaluate(cfg)
    except (FileNotFoundError, ValueError) as error:
        log.error("%s", error)
        raise SystemExit(2) from error


if __name__ == "__main__":
    main()
