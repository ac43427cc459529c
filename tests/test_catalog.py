"""One list per concept: the loss terms, metrics and sources of globaldiff.catalog are what the
losses, the config, the evaluation and the report use."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from torchmetrics import MetricCollection

from globaldiff import catalog, report
from globaldiff.config import CONFIG_DIR
from globaldiff.evaluation import BASELINES, SOURCE_PREFIXES, MotionEvaluation
from globaldiff.kinematics import Skeleton, random_rotation_matrix
from globaldiff.losses import ConstraintLosses
from globaldiff.representation import MotionRepresentation


def test_loss_config_lists_every_term_with_its_catalog_default():
    config = OmegaConf.load(CONFIG_DIR / "loss" / "default.yaml")
    for term in catalog.LOSS_TERMS:
        assert config[term.name] == pytest.approx(term.weight), term.name
    assert ConstraintLosses().weights == {t.name: t.weight for t in catalog.LOSS_TERMS}
    assert ConstraintLosses.TERMS == catalog.LOSS_TERM_NAMES


def test_an_unknown_loss_term_is_refused_with_the_known_ones():
    with pytest.raises(TypeError, match="unknown loss terms \\['anchors'\\].*'anchor'"):
        ConstraintLosses(anchors=1.0)


def test_the_ablation_rows_follow_the_catalog_terms():
    assert report.PAPER_ROWS == (
        "local",
        "global",
        "global + L_j",
        "global + L_j + L_s",
        "global + L_j + L_s + L_m",
    )
    label = report.derive_label(
        {"representation": "global", "loss": {t.name: 1.0 for t in catalog.LOSS_TERMS}}
    )
    assert label == report.PAPER_ROWS[-1]


def test_report_columns_and_sources_come_from_the_catalog():
    assert [key for key, _, _ in report.METRICS] == [
        m.key for m in catalog.METRICS if m.in_ablation
    ]
    assert [prefix for _, prefix in report.BASELINES] == ["gt_", "random_clip_", "mean_pose_"]
    assert {s.name: s.prefix for s in catalog.SOURCES} == SOURCE_PREFIXES
    assert catalog.metric("fgd_hands").part == "hands"
    with pytest.raises(KeyError, match="unknown metric 'fid'"):
        catalog.metric("fid")


def test_every_catalog_metric_is_a_key_of_an_evaluation():
    """What an evaluation computes and what the catalog lists are the same names."""
    representation = MotionRepresentation("global")
    generator = torch.Generator().manual_seed(0)

    def features(frames, rep):
        return frames[::16, :4].float()

    evaluation = MotionEvaluation(
        features, 4, torch.ones(55),
        part_features={"body": (features, 4), "hands": (features, 4)},
    )  # fmt: skip
    for key in range(2):
        rotations = random_rotation_matrix(1, 160, 55, generator=generator)
        motion = representation.from_local_rotations(rotations, torch.zeros(1, 160, 3))[0]
        recording = {
            "motion": motion.float(),
            "rest_joints": Skeleton.smplx().rest_joints,
            "expressions": torch.zeros(160, 100),
        }
        model = (motion.float() + 0.01, representation, torch.full((160, 100), 0.1))
        baselines = {name: (motion.float(), representation, None) for name in BASELINES}
        evaluation.update(
            recording, representation, {"model": model, **baselines},
            onsets=np.array([0.5, 1.5, 3.0]), key=key,
        )  # fmt: skip
    computed = evaluation.compute(intervals=False)
    # one metric set, cloned per source with the source's prefix
    for source in catalog.SOURCES:
        collection = evaluation.sources[source.name]
        assert isinstance(collection, MetricCollection) and collection.prefix == (
            source.prefix or None
        )
        names = {k.removeprefix(source.prefix) for k in collection.keys()}  # noqa: SIM118 (prefixed)
        expected = {m.key for m in catalog.METRICS if not m.model_only}
        assert names - {"face"} == expected, source.name
    assert "face" in evaluation.sources["model"] and "face" not in evaluation.sources["mean_pose"]
    for source in catalog.SOURCES:
        for spec in catalog.METRICS:
            if source.name == "model" or not spec.model_only:
                assert f"{source.prefix}{spec.key}" in computed, (source.name, spec.key)


def test_every_task_config_is_a_catalog_stage_and_builds_through_from_config():
    from hydra.utils import get_class

    on_disk = sorted(path.stem for path in (CONFIG_DIR / "task").glob("*.yaml"))
    assert on_disk == sorted(catalog.TASKS)
    for task in catalog.TASKS:
        target = OmegaConf.load(CONFIG_DIR / "task" / f"{task}.yaml").get("module", {})
        target = target.get("_target_") or "globaldiff.lightning.GlobalDiffModule"  # quickstart
        assert callable(get_class(target).from_config), task
