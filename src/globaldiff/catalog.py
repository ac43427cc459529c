"""The names every part of the framework agrees on: loss terms, metrics, the sources an evaluation
scores, the training stages and the splits.

One list per concept. The losses, the evaluation, the training loop's results, ``conf/loss`` and
``globaldiff-report`` all read these, so a new loss term is one :class:`LossTerm` here plus its
computation in :mod:`globaldiff.losses` (and its weight in ``conf/loss/default.yaml``), and a new
metric is one :class:`MetricSpec` here plus its computation in :mod:`globaldiff.evaluation`.
Plain data, no torch: the report and the CLI read it without importing the models.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "ABLATION_TERMS",
    "BASELINE_SOURCES",
    "DATA_NOT_LEARNT",
    "EVALUATED_SPLITS",
    "GENERATOR_TASKS",
    "LOSS_TERMS",
    "LOSS_TERM_NAMES",
    "METRICS",
    "PRETRAINED_TASKS",
    "SOURCES",
    "SPLITS",
    "TASKS",
    "LossTerm",
    "MetricSpec",
    "Source",
    "metric",
    "trained_model_name",
]


# --------------------------------------------------------------------------- loss terms
@dataclass(frozen=True)
class LossTerm:
    """One term of :class:`~globaldiff.losses.ConstraintLosses`.

    ``name`` is its weight's key (``loss.<name>``) and its logged name (``train/loss_<name>``);
    ``symbol`` the paper's name; ``weight`` the official code's default. ``ablation`` terms name
    the rows of the paper's ablation when on (``"global + L_j + L_s"``, in this order).
    """

    name: str
    symbol: str
    weight: float
    description: str
    ablation: bool = False


LOSS_TERMS: tuple[LossTerm, ...] = (
    LossTerm("simple", "L_simple", 1.0, "MSE on the frames in the network's space"),
    LossTerm("position", "L_pos", 1.0, "joint positions + 10 x (velocity + acceleration)"),
    LossTerm("anchor", "L_j", 1.0, "6 virtual anchors per joint", ablation=True),
    LossTerm("angular", "L_s", 1.0, "angular matrix of bone directions", ablation=True),
    LossTerm("latent", "L_m", 0.2, "latents of the frozen motion VAE, per scale", ablation=True),
    LossTerm("geodesic", "L_geo", 1e-3, "rotation angles + L1 translation (official code only)"),
    LossTerm("seed", "L_seed", 0.1, "the same on the seed frames (official code only)"),
)
LOSS_TERM_NAMES: tuple[str, ...] = tuple(term.name for term in LOSS_TERMS)
ABLATION_TERMS: tuple[LossTerm, ...] = tuple(term for term in LOSS_TERMS if term.ablation)


# --------------------------------------------------------------------------- sources
@dataclass(frozen=True)
class Source:
    """What an evaluation scores: the model or a baseline. ``prefix`` starts its keys in results
    (``gt_fgd``); ``label`` is its row in tables."""

    name: str
    label: str
    prefix: str


SOURCES: tuple[Source, ...] = (
    Source("model", "model", ""),
    Source("ground_truth", "ground truth", "gt_"),
    Source("random_clip", "random clip", "random_clip_"),
    Source("mean_pose", "mean pose", "mean_pose_"),
)
BASELINE_SOURCES: tuple[Source, ...] = SOURCES[1:]


# --------------------------------------------------------------------------- metrics
@dataclass(frozen=True)
class MetricSpec:
    """One metric of an evaluation's results (``results.json``) and of the report.

    ``goal``: ``True`` when higher is better, ``False`` when lower is, ``None`` when the value
    closest to the ground truth's is best. ``header`` is its column in the ablation table (the
    paper's name where it has one), ``summary_header`` in one evaluation's table. ``optional``
    metrics are columns only where some job has them (older results lack them; per-part FGD
    needs part evaluators); ``in_ablation=False`` keeps one out of the ablation table.
    ``model_only``: measured for the model and not for the baselines (the face). ``part``: the
    joint group of a per-part FGD (its evaluator reads only those joints).
    """

    key: str
    header: str
    summary_header: str
    goal: bool | None
    optional: bool = False
    in_ablation: bool = True
    model_only: bool = False
    part: str | None = None


# In the ablation table's order; the first four are the paper's columns.
METRICS: tuple[MetricSpec, ...] = (
    MetricSpec("fgd", "FGD ↓", "FGD ↓", False),
    MetricSpec("beat_align", "BeatAlign ↑", "BeatAlign ↑", True),
    MetricSpec("diversity", "Diversity ↑", "Diversity ↑", True),
    MetricSpec("face_mse", "MSE ↓", "face MSE ↓", False, model_only=True),
    MetricSpec("face_lvd", "LVD ↓", "face LVD ↓", False, in_ablation=False, model_only=True),
    MetricSpec("jitter", "Jitter →GT", "Jitter (m/s²)", None, optional=True),
    MetricSpec("fingertip_jitter", "Fingertip jitter →GT", "Fingertip jitter", None, optional=True),
    MetricSpec("fgd_body", "FGD body ↓", "FGD body ↓", False, optional=True, part="body"),
    MetricSpec("fgd_hands", "FGD hands ↓", "FGD hands ↓", False, optional=True, part="hands"),
)


def metric(key: str) -> MetricSpec:
    """The :class:`MetricSpec` of ``key``."""
    for spec in METRICS:
        if spec.key == key:
            return spec
    raise KeyError(f"unknown metric {key!r}: choose among {[m.key for m in METRICS]}")


# --------------------------------------------------------------------------- stages
# The training stages (``task=``, one conf/task entry each): the two pretrained artefacts, then
# the generator, alone or as the quickstart pipeline (pretraining, evaluation and a clip around it).
PRETRAINED_TASKS = ("vae", "evaluator")
GENERATOR_TASKS = ("generator", "quickstart")
TASKS = PRETRAINED_TASKS + GENERATOR_TASKS


def trained_model_name(task: str, part: str | None = None) -> str:
    """What the console's stage lines call the model a ``task`` trains: ``generator``, ``VAE``,
    ``FGD evaluator``, or for a part evaluator (``part``: ``body``, ``hands``) ``hands evaluator``."""
    if task in GENERATOR_TASKS:
        return "generator"
    if task == "evaluator":
        return "FGD evaluator" if part in (None, "all") else f"{part} evaluator"
    return {"vae": "VAE"}.get(task, task)


# Data settings that change how fast, not what, a model learns: left out of the pretrained
# artefacts' keys and of what identifies a run's model on resume.
DATA_NOT_LEARNT = ("batch_size", "eval_batch_size", "num_workers", "progress", "cache_dir")


# --------------------------------------------------------------------------- splits
SPLITS = ("train", "val", "test")
# The splits a model is scored on, the held-out test split first.
EVALUATED_SPLITS = ("test", "val")
