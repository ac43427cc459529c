"""``globaldiff-eval``: score motion on whole recordings of a split.

    globaldiff-eval ckpt_path=C split=val|test [evaluator_ckpt_path=E|auto|null] [trainer=ddp_sim]
    globaldiff-eval pred_dir=D split=test [data=beat2_speaker2 data.root=...] [evaluator_ckpt_path=...]

The first generates every recording with a generator checkpoint; the second scores BEAT2 npz
files written by any method (EMAGE's, the official GlobalDiff's, this project's). Both print a
table and write ``metrics.json`` (every metric with its 95% interval) in the run directory, with
the ``metrics`` group's protocol. :func:`evaluate` is the plain function behind it.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from ..config import CONFIG_DIR
from ..report import print_results, results_markdown
from ..utils.console import quiet_third_party

log = logging.getLogger(__name__)

__all__ = ["evaluate", "main", "print_results", "results_markdown"]

USAGE = (
    "globaldiff-eval ckpt_path=<run>/checkpoints/last.ckpt split=val, or "
    "globaldiff-eval pred_dir=<folder of BEAT2 npz files> split=test"
)


def _training_config(cfg: DictConfig) -> DictConfig:
    """The training config whose pretrained-artefact keys match this evaluation's settings."""
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import open_dict

    from ..config import load_config

    if GlobalHydra.instance().is_initialized():
        # Inside this Hydra app: compose the training config with the same search path, leaving
        # the app's own Hydra state (run directory, logging) as it is.
        from hydra import compose

        train_cfg = compose("train")
    else:
        train_cfg = load_config([])
    with open_dict(train_cfg):
        for key in ("paths", "data", "audio", "model", "pretrain", "trainer", "metrics"):
            train_cfg[key] = cfg[key]
        train_cfg.run_dir = cfg.run_dir
    return train_cfg


def _resolve_pretrained(cfg: DictConfig) -> str | None:
    """``evaluator_ckpt_path`` (a path, ``null``, or ``auto``: the cached evaluator of this
    corpus) and ``metrics.part_evaluators``' ``auto`` entries, found or built exactly as
    ``globaldiff-train`` would, from one composed training config. Returns the evaluator's path
    (``None``: no FGD) and sets the part evaluators' paths in ``cfg``."""
    from omegaconf import open_dict

    from ..pretrained import resolve_part_evaluators, resolve_spec
    from ..training import train

    spec = cfg.get("evaluator_ckpt_path")
    if cfg.metrics.get("fgd_evaluator", "project") == "emage":
        spec = None  # EMAGE's released file measures FGD (metrics.emage_evaluator_path)
    parts = cfg.metrics.get("part_evaluators") or {}
    need_parts = any(path in ("auto", "train") for path in parts.values())
    if spec in (None, "", "null"):
        evaluator = None
    elif spec not in ("auto", "train"):
        evaluator = str(spec)
    if spec not in ("auto", "train") and not need_parts:
        return evaluator
    train_cfg = _training_config(cfg)
    if spec in ("auto", "train"):
        evaluator = resolve_spec(train_cfg, "evaluator", spec, train_fn=train)
    if need_parts:
        resolve_part_evaluators(train_cfg, train)
        with open_dict(cfg):
            cfg.metrics.part_evaluators = train_cfg.metrics.part_evaluators
    return evaluator


def check_audio_features(generator, audio, ckpt_path: str) -> None:
    """Refuse audio features of another width than the generator was trained on (the data's
    features would not fit its audio projection, or would mean something else)."""
    expected = generator.network.config["audio_dim"]
    if audio.dim == expected:
        return
    trained = generator.hparams.get("audio_config") or {}
    hint = trained.get("_target_", "").rsplit(".", 1)[-1] or (
        "WavLM-large for the official releases"
        if generator.hparams.get("official_checkpoint")
        else "unknown"
    )
    raise ValueError(
        f"{ckpt_path} was trained on {expected}-d audio features ({hint}), but audio="
        f"{type(audio).__name__} gives {audio.dim}: evaluate with the features it was trained on "
        "(audio=wavlm audio.model_dir=<local WavLM-large folder> for 1024-d features)"
    )


def _check_request(cfg: DictConfig) -> None:
    given = [key for key in ("ckpt_path", "pred_dir") if cfg.get(key) not in (None, "")]
    if not given:
        raise ValueError(f"give ckpt_path= or pred_dir= (what to score), e.g. {USAGE}")
    if len(given) == 2:
        raise ValueError(f"give ckpt_path= or pred_dir=, not both, e.g. {USAGE}")
    if cfg.split not in ("val", "test"):
        raise ValueError(f"split must be val or test, got {cfg.split!r}")
    if cfg.get("ckpt_path") and not Path(cfg.ckpt_path).is_file():
        raise FileNotFoundError(f"generator checkpoint not found: {cfg.ckpt_path} (ckpt_path=)")


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Score ``cfg.ckpt_path`` (a generator) or ``cfg.pred_dir`` (motion files) on ``cfg.split``;
    returns the metrics (also in ``metrics.json``)."""
    import json

    import lightning as L
    from hydra.utils import instantiate

    from ..evaluation import MetricSettings, score_motion_files
    from ..lightning.evaluation import GeneratorScorer, load_evaluator, mean_pose_frame
    from ..representation import MotionRepresentation
    from ..utils.console import stage
    from ..utils.io import atomic_output

    _check_request(cfg)
    L.seed_everything(cfg.seed, workers=True)
    generator = None
    if cfg.get("ckpt_path"):
        from ..lightning import GlobalDiffModule
        from ..lightning.globaldiff_module import SAMPLING_KEYS

        generator = GlobalDiffModule.load_for_sampling(
            cfg.ckpt_path, dict(cfg.get("sampling") or {}),
            official=dict(cfg.get("official") or {}), map_location="cpu",
        )  # fmt: skip
        representation = generator.representation
    else:
        representation = MotionRepresentation("global")
    evaluator_path = _resolve_pretrained(cfg)
    evaluator = load_evaluator(evaluator_path)
    if evaluator is None and cfg.metrics.get("fgd_evaluator", "project") == "project":
        log.warning("no FGD evaluator (evaluator_ckpt_path=null): FGD is null, the rest is scored")
    audio = instantiate(cfg.audio)
    if generator is not None:
        check_audio_features(generator, audio, cfg.ckpt_path)
    data = instantiate(cfg.data, representation=representation.kind, audio=audio)
    data.prepare_data()
    data.setup("test")
    recordings = data.recordings(cfg.split)[: cfg.max_sequences]
    scorer = GeneratorScorer.for_data(
        evaluator, MetricSettings.from_config(cfg.metrics), data, representation
    )
    out_path = Path(cfg.run_dir) / "metrics.json"
    extra = {"split": cfg.split, "evaluator": evaluator_path, **scorer.provenance()}
    if generator is not None:
        from ..lightning.evaluation import EvaluationRun

        run = EvaluationRun(
            generator, scorer, recordings, out_path, seed=cfg.seed, steps=cfg.steps,
            precision=str(cfg.precision),
            extra={
                **extra, "ckpt_path": str(cfg.ckpt_path), "precision": str(cfg.precision),
                "sampling": {
                    **{k: generator.hparams.get(k) for k in SAMPLING_KEYS},
                    **generator.flow.config,
                    "use_ema": generator.ema is not None,
                },
            },
        )  # fmt: skip
        trainer = instantiate(
            cfg.trainer,
            logger=False,
            enable_checkpointing=False,
            use_distributed_sampler=False,
            default_root_dir=cfg.run_dir,
        )
        with stage(f"evaluating {cfg.split}"):
            trainer.test(run, verbose=False)
        results = run.results
        if trainer.global_rank == 0:
            print_results(results)
        return results
    # Motion files: one process; the baselines that the data allows.
    baselines = ["ground_truth"]
    if len(recordings) > 1:
        baselines.append("random_clip")
    mean_pose = None
    if data.cache.meta.get("stats_split", "train") == "train":
        baselines.append("mean_pose")
        mean_pose = mean_pose_frame(data.stats["motion_mean"])
    evaluation = scorer.settings.build(scorer.evaluator, scorer.mean_speed, baselines=baselines)
    with stage(f"evaluating {cfg.split}"):
        scored = score_motion_files(
            cfg.pred_dir, recordings, representation, evaluation, mean_pose,
            min_coverage=float(cfg.min_coverage),
        )  # fmt: skip
    results = {**evaluation.compute(), **extra, **scored, "pred_dir": str(cfg.pred_dir)}
    with atomic_output(out_path) as tmp:
        tmp.write_text(json.dumps(results, indent=2, sort_keys=True))
    print_results(results)
    return results


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="eval")
def main(cfg: DictConfig) -> None:
    quiet_third_party()
    if cfg.get("print_config"):
        log.info("\n%s", OmegaConf.to_yaml(cfg))
    try:
        evaluate(cfg)
    except (FileNotFoundError, ValueError) as error:  # EmageFileError is a ValueError
        log.error("%s", error)
        raise SystemExit(2) from error


if __name__ == "__main__":
    main()
