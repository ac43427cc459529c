"""Aggregate an ablation multirun into the paper's table (``globaldiff-report``).

A Hydra multirun directory (``outputs/multirun/<date>_<time>/``) holds one folder per job; every
finished ``globaldiff-train`` job wrote ``<job dir>/results.json`` with its configuration
(``ablation_label``, ``representation``, ``loss``, ``seed``, ...) and its evaluation metrics per
split under ``splits``. Jobs are grouped into table rows by configuration, ignoring the seed, and
each cell is the mean over the row's seeds with its 95% confidence interval (Student t over the
seeds; for a single seed, the job's own interval ``<metric>_ci`` when it has one). Cells
whose difference from the row above, or from the best row, is not statistically significant are
marked (see :data:`LEGEND` and :func:`compare_stats`)::

    from globaldiff.report import write_report

    paths = write_report("outputs/multirun/2026-12-13_10-00-00", split="test")
    # {"markdown": .../ablation.md, "csv": .../ablation.csv, "png": .../ablation.png,
    #  "steps_csv": .../ablation_steps.csv}

Each ablation step (a model row against the row above it) is also given as the difference of the
means with its 95% Welch interval and p, and that p Holm-adjusted over all the steps and metrics
(:func:`step_effects`): the table's marks say whether a step is significant, the steps say by how
much it moved each metric and whether that survives the number of tests read together.

or from the shell ``globaldiff-report outputs/multirun/2026-12-13_10-00-00 [--split val]``.

The steps are also available one by one: :func:`collect_results` (read the files),
:func:`aggregate` (the table rows, with their statistics and comparisons),
:func:`format_markdown`, :func:`build_report` (rows, title and notes together) and
:meth:`Report.write`. Neither torch nor lightning is imported here.
"""

from __future__ import annotations

import csv
import json
import math
import re
import textwrap
import warnings
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from .catalog import ABLATION_TERMS, BASELINE_SOURCES, EVALUATED_SPLITS, SOURCES
from .catalog import METRICS as CATALOG_METRICS
from .utils.io import atomic_output

__all__ = [
    "CONFIDENCE",
    "LEGEND",
    "METRICS",
    "PAPER_ROWS",
    "SIGNIFICANCE_LEVEL",
    "Comparison",
    "Difference",
    "MetricStats",
    "Report",
    "aggregate",
    "best_model_rows",
    "build_report",
    "collect_results",
    "compare_stats",
    "csv_columns",
    "derive_label",
    "difference",
    "evaluation_settings",
    "format_cell",
    "format_difference",
    "format_markdown",
    "format_steps_markdown",
    "legend",
    "plot_caption",
    "step_effects",
    "summarize",
    "table_cells",
    "table_metrics",
    "write_report",
    "write_steps_csv",
]

SPLITS = EVALUATED_SPLITS
# (key in results.json, table header, goal), from :data:`globaldiff.catalog.METRICS`: goal True
# when higher is better, False when lower is better, None when the value closest to the ground
# truth's (the ``gt_<key>`` row) is best.
METRICS: tuple[tuple[str, str, bool | None], ...] = tuple(
    (m.key, m.header, m.goal) for m in CATALOG_METRICS if m.in_ablation
)
# Columns shown only when some job has them (results.json files before the jitter metrics lack
# them; per-part FGD needs metrics.part_evaluators); the others are always in the table.
OPTIONAL_METRICS = frozenset(m.key for m in CATALOG_METRICS if m.optional)
# The paper's ablation rows, in the paper's order; other rows follow, sorted by label.
PAPER_ROWS = (
    "local",
    "global",
    *(
        "global + " + " + ".join(term.symbol for term in ABLATION_TERMS[:n])
        for n in range(1, len(ABLATION_TERMS) + 1)
    ),
)
# Baseline rows: (label, key prefix in a split's metrics), drawn above the model rows.
BASELINES = tuple((source.label, source.prefix) for source in BASELINE_SOURCES)
# Loss weights that switch a term into a derived label, in label order.
# L_simple and L_pos are on in every ablation row; the rows differ in the multi-level constraints.
LOSS_TERMS = tuple((term.name, term.symbol) for term in ABLATION_TERMS)
CONFIDENCE = 0.95  # of the across-seed t-intervals
SIGNIFICANCE_LEVEL = 0.05  # Welch's test: not significant when p >= this
NOT_SIGNIFICANT_PREVIOUS = "†"  # no significant difference from the model row above
NOT_SIGNIFICANT_BEST = "≈"  # no significant difference from the best model row
# Per metric in ablation.csv, in this order (``gt_gap`` only for the closest-to-GT metrics).
CSV_STATS = (
    "mean", "std", "n", "half_width", "lo", "hi", "interval", "boot_half_width",
    "p_prev", "sig_prev", "p_best", "sig_best",
)  # fmt: skip
DIFF_STATS = ("delta", "lo", "hi", "p", "p_holm")  # per metric in ablation_steps.csv
LEGEND_LINES = (
    "cells: mean ± half-width of the 95% confidence interval of the mean across seeds, "
    "h = t(0.975, n-1) · s / √n (Student t; s the sample standard deviation, ddof=1; n seeds). "
    "A row with one seed shows its value and that job's own 95% interval `[lo, hi]` over 10 s "
    "blocks of the test recordings (`<metric>_ci` in its results.json), or `± -` without one.",
    "**bold**: the best model row per metric; "
    f"{NOT_SIGNIFICANT_BEST}: not significantly different from the best row; "
    f"{NOT_SIGNIFICANT_PREVIOUS}: not significantly different from the model row above it (the "
    "previous ablation step); *italic*: baselines (mean over all jobs, interval across jobs, "
    "not tested).",
    "significance: when both rows have >= 2 seeds, Welch's t-test on the per-seed values "
    "(unequal variances), not significant when p >= 0.05; when either row has one seed, not "
    "significant when the two cells' intervals overlap (a conservative check: overlapping "
    "intervals can still hide a real difference), and no mark when an interval is missing.",
)
LEGEND = " ".join(LEGEND_LINES)
CLOSEST_LEGEND = (
    "{names}: best when closest to the ground truth's (the *ground truth* row), not when "
    "smallest: bold is the smallest |mean - ground truth|, and the marks test the per-seed "
    "distance |value - ground truth| (a one-seed row: its interval mapped to that distance)."
)
OUTPUT_NAMES = {
    "markdown": "ablation.md",
    "csv": "ablation.csv",
    "png": "ablation.png",
    "steps_csv": "ablation_steps.csv",
}
STEPS_TITLE = "Change from the row above"
STEPS_LEGEND = (
    "each model row against the model row above it (the ablation's steps): the difference of "
    "the row means (the row minus the row above) with the 95% confidence interval of that "
    "difference from Welch's t-test (unequal variances, Welch-Satterthwaite degrees of freedom: "
    "`scipy.stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)`) and its two-sided "
    "p; the difference is significant at 0.05 when the interval excludes 0. `Holm`: that p "
    "adjusted by Holm's step-down method over every p of this section (all steps and metrics "
    "together), so that the chance of any false positive among them is at most 0.05 where "
    "Holm < 0.05: with many steps and metrics, some unadjusted p < 0.05 are expected by chance "
    "alone. For the jitter "
    "columns this is the change of the value itself (the table's marks test the distance to the "
    "ground truth's). `-`: a row has one seed, or no value."
)

Stat = tuple[float, float | None]
Interval = tuple[float, float]


@dataclass(frozen=True)
class MetricStats:
    """One metric of one table row over its jobs (seeds).

    ``values`` are the per-job values in job order and ``intervals`` the per-job bootstrap
    intervals ``<metric>_ci`` aligned with them (``None`` where a job has none). ``std`` is the
    sample standard deviation (ddof=1) and ``half_width`` the half-width of the 95% t-interval of
    the mean, ``t_{0.975, n-1} * std / sqrt(n)``; both ``None`` when ``n == 1``.
    ``boot_half_width`` is the mean over the jobs that have one of their bootstrap intervals'
    half-widths ``(hi - lo) / 2`` (``None`` when no job has one).
    """

    values: tuple[float, ...]
    intervals: tuple[Interval | None, ...]
    mean: float
    std: float | None
    n: int
    half_width: float | None
    boot_half_width: float | None

    @property
    def interval(self) -> Interval | None:
        """The interval the table shows: ``mean ± half_width`` (n >= 2), else the job's
        bootstrap interval, else ``None``."""
        if self.half_width is not None:
            return self.mean - self.half_width, self.mean + self.half_width
        return self.intervals[0] if self.n == 1 else None

    @property
    def interval_kind(self) -> str | None:
        """``"t"`` (across seeds), ``"job"`` (one seed: the job's own interval over test blocks) or
        ``None``."""
        if self.half_width is not None:
            return "t"
        return "job" if self.interval is not None else None

    def as_tuple(self) -> Stat:
        return self.mean, self.std


@dataclass(frozen=True)
class Comparison:
    """Whether one row's metric differs significantly from another row's (:func:`compare_stats`).

    ``test`` is ``"welch"`` (``p_value`` set), ``"overlap"`` (``overlap`` set: whether the two
    cells' intervals overlap) or ``None`` when it cannot be decided (an interval is missing, or
    the values are all equal); ``significant`` is then ``None`` too. ``other`` names the row
    compared with.
    """

    other: str
    test: str | None
    p_value: float | None = None
    overlap: bool | None = None
    significant: bool | None = None

    def csv_value(self) -> str:
        """The p-value, ``"overlap"`` / ``"no overlap"``, or ``""`` when undecided."""
        if self.test == "welch" and self.p_value is not None:
            return repr(self.p_value)
        if self.test == "overlap":
            return "overlap" if self.overlap else "no overlap"
        return ""


@dataclass(frozen=True)
class Difference:
    """One metric's change between two rows (:func:`difference`): ``delta`` = mean of the row
    minus mean of the other, ``(lo, hi)`` the 95% Welch confidence interval of ``delta`` and
    ``p_value`` Welch's two-sided p; the last three are ``None`` when a row has one seed (or the
    test is undefined). ``p_holm`` is ``p_value`` adjusted for the other tests it is read with
    (:func:`holm_adjust`; :func:`step_effects` sets it over all its steps and metrics)."""

    delta: float
    lo: float | None = None
    hi: float | None = None
    p_value: float | None = None
    p_holm: float | None = None


def _natural_key(path: Path) -> list[Any]:
    """Sort ``2/`` before ``10/``: digit runs compare as numbers."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.as_posix())]


def _relative(path: Path, root: Path) -> str:
    try:
        rel = Path(path).relative_to(root).as_posix()
    except ValueError:
        return Path(path).as_posix()
    return f"{rel}/" if rel != "." else "./"


def collect_results(multirun_dir: str | Path) -> tuple[list[dict[str, Any]], list[Path]]:
    """Read every ``results.json`` below ``multirun_dir`` (searched recursively).

    Returns ``(results, missing)``:

    - ``results``: one dict per file, as written by the job (``task``, ``ablation``,
      ``ablation_label``, ``representation``, ``loss``, ``seed``, ``splits``, ...; only
      ``splits``, a dict ``{split: {metric: value}}``, is required) plus ``"job_dir"``, the
      folder holding the file (a :class:`~pathlib.Path`); sorted by job dir, ``2/`` before
      ``10/``.
    - ``missing``: the job folders (those with a ``.hydra/`` folder) that hold no
      ``results.json`` at or below them, and sit in no folder that does (a job's own sub-runs,
      such as an evaluation run inside it, are part of it): failed or unfinished jobs, sorted
      likewise.

    Raises ``FileNotFoundError`` when ``multirun_dir`` is not a folder or holds no
    ``results.json`` at all, and ``ValueError`` naming the file when one is not valid JSON, not
    a JSON object, or has no ``splits`` object.
    """
    root = Path(multirun_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"multirun directory not found: {root}")
    files = sorted(root.rglob("results.json"), key=_natural_key)
    job_dirs = sorted({p.parent for p in root.rglob(".hydra") if p.is_dir()}, key=_natural_key)
    if not files:
        unfinished = f" ({len(job_dirs)} job folder(s) without one)" if job_dirs else ""
        raise FileNotFoundError(
            f"no results.json found under {root}{unfinished}; expected <job>/results.json "
            "written by globaldiff-train jobs (one folder per job of a Hydra multirun)"
        )
    results = []
    for path in files:
        try:
            data = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise ValueError(f"malformed JSON in {path}: {error}") from error
        if not isinstance(data, dict):
            raise ValueError(f"{path} holds a JSON {type(data).__name__}, expected an object")
        if not isinstance(data.get("splits"), dict):
            raise ValueError(f"{path} has no 'splits' object ({{split: {{metric: value}}}})")
        data["job_dir"] = path.parent
        results.append(data)
    done = [p.parent for p in files]
    # A job's own sub-runs (an evaluation run inside its folder) are part of that job.
    missing = [
        job
        for job in job_dirs
        if not any(d == job or job in d.parents or d in job.parents for d in done)
    ]
    return results, missing


def derive_label(result: dict[str, Any]) -> str:
    """The row label of one job: ``ablation_label`` when set, otherwise derived.

    The derived label is the representation (``"local"``/``"global"``, ``"unknown"`` when
    absent) followed by each enabled constraint (weight > 0) in this order: ``" + L_j"``
    (``anchor``), ``" + L_s"`` (``angular``), ``" + L_m"`` (``latent``), so default runs line up
    with the paper's rows (e.g. ``"global + L_j"``); ``" (no L_pos)"`` is appended when the
    position loss is off. Without ``representation`` and ``loss`` the ``ablation`` config name is
    used if present, else ``"unknown"``.
    """
    label = result.get("ablation_label")
    if label:
        return str(label)
    representation = result.get("representation")
    loss = result.get("loss")
    if representation is None and not isinstance(loss, dict) and result.get("ablation"):
        return str(result["ablation"])
    parts = [str(representation or "unknown")]
    if isinstance(loss, dict):
        for key, name in LOSS_TERMS:
            weight = loss.get(key)
            if isinstance(weight, (int, float)) and weight > 0:
                parts.append(name)
        position = loss.get("position")
        if isinstance(position, (int, float)) and position <= 0:
            return " + ".join(parts) + " (no L_pos)"
    return " + ".join(parts)


def _row_order(label: str) -> tuple[int, str]:
    if label in PAPER_ROWS:
        return PAPER_ROWS.index(label), ""
    return len(PAPER_ROWS), label


def _value(metrics: dict[str, Any], key: str) -> float | None:
    value = metrics.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) else None


def _interval(metrics: dict[str, Any], key: str) -> Interval | None:
    """``metrics[key]`` as ``(lo, hi)`` when it is a pair of finite numbers with lo <= hi."""
    value = metrics.get(key)
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        return None
    ends = [_value({"v": v}, "v") for v in value]
    if ends[0] is None or ends[1] is None or ends[0] > ends[1]:
        return None
    return ends[0], ends[1]


def summarize(
    values: Sequence[float], intervals: Sequence[Interval | None] | None = None
) -> MetricStats | None:
    """The :class:`MetricStats` of one row's per-seed ``values`` (``None`` for no value).

    ``intervals`` are the per-job bootstrap intervals aligned with ``values`` (default none).
    The half-width is ``scipy.stats.t.ppf(0.975, n - 1) * s / sqrt(n)`` for ``n >= 2``.
    """
    from scipy import stats

    if not len(values):
        return None
    intervals = tuple(intervals) if intervals is not None else (None,) * len(values)
    if len(intervals) != len(values):
        raise ValueError(f"{len(intervals)} intervals for {len(values)} values")
    array = np.asarray(values, dtype=np.float64)
    n = len(array)
    std = half_width = None
    if n > 1:
        std = float(array.std(ddof=1))
        quantile = float(stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1))
        half_width = quantile * std / math.sqrt(n)
    widths = [(hi - lo) / 2 for lo, hi in (i for i in intervals if i is not None)]
    return MetricStats(
        values=tuple(float(v) for v in array), intervals=intervals, mean=float(array.mean()),
        std=std, n=n, half_width=half_width,
        boot_half_width=float(np.mean(widths)) if widths else None,
    )  # fmt: skip


def _split_of(result: dict[str, Any], split: str) -> tuple[str | None, dict[str, Any]]:
    """The split used for one job: ``split`` if it has it, else the other one, else none."""
    splits = result["splits"]
    for name in (split, *(s for s in SPLITS if s != split)):
        if isinstance(splits.get(name), dict):
            return name, splits[name]
    return None, {}


def aggregate(results: Iterable[dict[str, Any]], split: str = "test") -> list[dict[str, Any]]:
    """The table rows of ``results`` (as returned by :func:`collect_results`) on ``split``.

    Each row is a dict::

        {"method": str, "kind": "baseline" | "model", "seeds": int, "split": str,
         "fgd": (mean, std) | None, "beat_align": ..., "diversity": ..., "face_mse": ...,
         "jitter": ..., "fingertip_jitter": ...,
         "stats": {metric: MetricStats | None},
         "vs_previous": {metric: Comparison | None}, "vs_best": {metric: Comparison | None},
         "job_dirs": [Path], "seed_values": [seed or None], "fallback": [Path],
         "skipped": [Path], "missing_values": {metric: count}}

    ``(mean, std)``: ``std`` is the sample standard deviation over seeds (ddof=1), ``None`` with
    a single value; a metric is ``None`` when no job of the row has it. ``stats`` holds the
    full :class:`MetricStats` (per-seed values, n, 95% t half-width, the jobs' bootstrap
    intervals ``<metric>_ci`` and their mean half-width). ``vs_previous`` compares a model row
    with the model row above it and ``vs_best`` with the best model row (:func:`compare_stats`;
    for the closest-to-ground-truth metrics on the distance to the ground truth); both are
    empty for baselines, the first model row and the best row. ``seeds`` counts the jobs that
    contributed; ``split`` names the split(s) they used, ``"test+val"`` when mixed.
    ``fallback`` lists the jobs that had no ``split`` and used the other split, ``skipped``
    those with neither, ``missing_values`` how many contributing jobs lacked each metric (only
    non-zero counts, only metrics some job has). Non-finite values count as missing.

    Rows come in this order: the baselines (``"ground truth"``, then ``"random clip"`` and
    ``"mean pose"`` where their ``random_clip_*``/``mean_pose_*`` keys exist), each over all
    jobs of the ``gt_*``/... keys (ground truth has no MSE; its FGD comes from ``gt_fgd`` when
    present); then the model rows (one per :func:`derive_label`), the paper's
    :data:`PAPER_ROWS` first in the paper's order, then any others sorted by label.
    """
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    groups: dict[str, list[dict[str, Any]]] = {}
    for result in results:
        groups.setdefault(derive_label(result), []).append(result)
    every_job = [job for jobs in groups.values() for job in jobs]
    used: list[dict[str, Any]] = []  # the metrics of every usable job
    for job in every_job:
        name, metrics = _split_of(job, split)
        if name is not None:
            used.append(metrics)
    prefixes = ("", *(prefix for _, prefix in BASELINES))
    active = [
        key
        for key, _, _ in METRICS
        if key not in OPTIONAL_METRICS
        or any(_value(m, p + key) is not None for m in used for p in prefixes)
    ]

    def _row(method: str, kind: str, jobs: list[dict[str, Any]], prefix: str) -> dict[str, Any]:
        row: dict[str, Any] = {
            "method": method, "kind": kind, "job_dirs": [], "seed_values": [], "fallback": [],
            "skipped": [], "missing_values": {}, "stats": {}, "vs_previous": {}, "vs_best": {},
        }  # fmt: skip
        columns: dict[str, list[float]] = {key: [] for key in active}
        intervals: dict[str, list[Interval | None]] = {key: [] for key in active}
        names = set()
        for job in jobs:
            name, metrics = _split_of(job, split)
            if name is None:
                row["skipped"].append(job.get("job_dir"))
                continue
            names.add(name)
            if name != split:
                row["fallback"].append(job.get("job_dir"))
            row["job_dirs"].append(job.get("job_dir"))
            row["seed_values"].append(job.get("seed"))
            for key in active:
                if prefix == "gt_" and key == "face_mse":
                    continue  # the ground truth's face error is 0 by definition
                value = _value(metrics, prefix + key)
                if value is None:
                    row["missing_values"][key] = row["missing_values"].get(key, 0) + 1
                else:
                    columns[key].append(value)
                    intervals[key].append(_interval(metrics, f"{prefix}{key}_ci"))
        row["seeds"] = len(row["job_dirs"])
        row["split"] = "+".join(s for s in SPLITS if s in names) or split
        for key, _, _ in METRICS:
            stats = summarize(columns[key], intervals[key]) if key in active else None
            row["stats"][key] = stats
            row[key] = stats.as_tuple() if stats is not None else None
        if prefix == "gt_":
            row["missing_values"].pop("fgd", None)  # gt_fgd is optional
        return row

    baselines = []
    for method, prefix in BASELINES:
        present = any(_value(m, prefix + key) is not None for m in used for key in active)
        if present or prefix == "gt_":
            row = _row(method, "baseline", every_job, prefix)
            row["fallback"], row["skipped"] = [], []  # reported once, on the model rows
            if prefix != "gt_":
                row["missing_values"] = {}
            baselines.append(row)
    models = [_row(label, "model", groups[label], "") for label in sorted(groups, key=_row_order)]
    rows = baselines + models
    _compare_rows(rows)
    return rows


def table_metrics(rows: Sequence[dict[str, Any]]) -> list[tuple[str, str, bool | None]]:
    """The :data:`METRICS` that are columns of the table of ``rows``: the core four always,
    the jitter metrics when some row has them."""
    return [
        metric
        for metric in METRICS
        if metric[0] not in OPTIONAL_METRICS or any(row.get(metric[0]) is not None for row in rows)
    ]


def _stats(row: dict[str, Any], key: str) -> MetricStats | None:
    return (row.get("stats") or {}).get(key)


def _mean(row: dict[str, Any], key: str) -> float | None:
    """The row's mean of ``key`` (also for rows built by hand with ``(mean, std)`` only)."""
    stats = _stats(row, key)
    if stats is not None:
        return stats.mean
    return row[key][0] if row.get(key) is not None else None


def _ground_truth(rows: Sequence[dict[str, Any]], key: str) -> float | None:
    """The target of a closest-to-ground-truth metric: the ground-truth row's mean."""
    for row in rows:
        if row["kind"] == "baseline" and row["method"] == "ground truth":
            return _mean(row, key)
    return None


def best_model_rows(rows: Sequence[dict[str, Any]]) -> dict[str, set[int]]:
    """For each metric, the indices (into ``rows``) of the best model rows by mean.

    Lower is better for FGD and MSE, higher for BeatAlign and Diversity, and for the jitter
    metrics the mean closest to the ground-truth row's (see :data:`METRICS`); ties are all
    best. A metric gets no best unless at least two model rows have a value (and, for jitter,
    the ground-truth row has one).
    """
    best: dict[str, set[int]] = {}
    for key, _, higher in METRICS:
        candidates = [
            (i, mean)
            for i, row in enumerate(rows)
            if row["kind"] == "model" and (mean := _mean(row, key)) is not None
        ]
        target = _ground_truth(rows, key)
        if len(candidates) < 2 or (higher is None and target is None):
            best[key] = set()
            continue
        if higher is None:  # closest to the ground truth: the largest -|mean - target|
            scores = [(i, -abs(v - target)) for i, v in candidates]
        else:
            scores = [(i, v if higher else -v) for i, v in candidates]
        goal = max(v for _, v in scores)
        best[key] = {i for i, v in scores if math.isclose(v, goal, rel_tol=1e-12, abs_tol=1e-300)}
    return best


def _welch_p(a: Sequence[float], b: Sequence[float]) -> float | None:
    """Welch's two-sided p-value; 0 or 1 when neither sample varies, ``None`` if undefined."""
    from scipy import stats

    if np.ptp(a) == 0 and np.ptp(b) == 0:  # the t statistic is 0/0 or x/0
        return 1.0 if math.isclose(a[0], b[0], rel_tol=1e-12, abs_tol=1e-300) else 0.0
    with warnings.catch_warnings():  # nearly constant samples: scipy's precision warning
        warnings.simplefilter("ignore", RuntimeWarning)
        p = float(stats.ttest_ind(a, b, equal_var=False).pvalue)
    return p if math.isfinite(p) else None


def compare_stats(
    a: MetricStats | None, b: MetricStats | None, other: str = ""
) -> Comparison | None:
    """Whether ``a`` and ``b`` (one metric of two rows) differ significantly.

    With >= 2 values in both: Welch's t-test (``scipy.stats.ttest_ind(a, b, equal_var=False)``)
    on the per-seed values, significant when ``p < 0.05``. When either has a single value: the
    intervals the table shows (:attr:`MetricStats.interval`: the t-interval for >= 2 seeds, the
    job's bootstrap interval for one) are compared, significant when they do not overlap, and
    undecided (``significant=None``) when either interval is missing. ``None`` when either
    side has no value. ``other`` names ``b`` in the result.
    """
    if a is None or b is None:
        return None
    if a.n >= 2 and b.n >= 2:
        p = _welch_p(a.values, b.values)
        if p is None:
            return Comparison(other, None)
        return Comparison(other, "welch", p_value=p, significant=p < SIGNIFICANCE_LEVEL)
    first, second = a.interval, b.interval
    if first is None or second is None:
        return Comparison(other, None)
    overlap = first[0] <= second[1] and second[0] <= first[1]
    return Comparison(other, "overlap", overlap=overlap, significant=not overlap)


def difference(a: MetricStats | None, b: MetricStats | None) -> Difference | None:
    """How much ``a`` differs from ``b`` (one metric of two rows): ``mean(a) - mean(b)`` with the
    95% confidence interval of the difference from Welch's t-test on the per-seed values
    (``scipy.stats.ttest_ind(a, b, equal_var=False).confidence_interval``; Welch-Satterthwaite
    degrees of freedom) and its p-value. ``None`` when either side has no value; only the
    difference when either has one value. Two rows that do not vary get a zero-width interval.
    """
    from scipy import stats

    if a is None or b is None:
        return None
    delta = a.mean - b.mean
    if a.n < 2 or b.n < 2:
        return Difference(delta)
    if np.ptp(a.values) == 0 and np.ptp(b.values) == 0:
        return Difference(delta, delta, delta, _welch_p(a.values, b.values))
    with warnings.catch_warnings():  # nearly constant samples: scipy's precision warning
        warnings.simplefilter("ignore", RuntimeWarning)
        result = stats.ttest_ind(a.values, b.values, equal_var=False)
        lo, hi = result.confidence_interval(CONFIDENCE)
    if not all(math.isfinite(float(v)) for v in (lo, hi, result.pvalue)):
        return Difference(delta)
    return Difference(delta, float(lo), float(hi), float(result.pvalue))


def holm_adjust(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment of ``m`` p-values (Holm 1979), in their given order: the
    ``i``-th smallest becomes ``max_{j <= i} min(1, (m - j + 1) p_(j))``. Rejecting where the
    adjusted p < alpha bounds the family-wise error rate at alpha under any dependence between
    the tests (the metrics of one model are strongly correlated)."""
    order = sorted(range(len(p_values)), key=lambda i: p_values[i])
    adjusted = [0.0] * len(p_values)
    running = 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (len(p_values) - rank) * p_values[index]))
        adjusted[index] = running
    return adjusted


def step_effects(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The ablation's steps: every model row of :func:`aggregate`'s ``rows`` after the first
    against the model row above it, ``{"method": str, "previous": str, "differences": {metric:
    Difference | None}}`` for the table's metrics (:func:`table_metrics`), in row order. Each
    p is also given Holm-adjusted over every p of the steps (``Difference.p_holm``): the steps
    are read as one family, all rows and metrics at once."""
    metrics = table_metrics(rows)
    models = [row for row in rows if row["kind"] == "model"]
    steps = [
        {
            "method": row["method"],
            "previous": previous["method"],
            "differences": {
                key: difference(_stats(row, key), _stats(previous, key)) for key, _, _ in metrics
            },
        }
        for previous, row in pairwise(models)
    ]
    tested = [
        (step["differences"], key)
        for step in steps
        for key, diff in step["differences"].items()
        if diff is not None and diff.p_value is not None
    ]
    adjusted = holm_adjust([differences[key].p_value for differences, key in tested])
    for (differences, key), p_holm in zip(tested, adjusted, strict=True):
        differences[key] = replace(differences[key], p_holm=p_holm)
    return steps


def format_difference(diff: Difference | None) -> str:
    """``"-12.34 [-40.1, 15.5] p=0.31 Holm 1"`` (4 significant digits, p to 2; ``Holm`` where
    the p is adjusted), ``"-12.34"`` without an interval, ``"-"`` without a value."""
    if diff is None:
        return "-"
    text = f"{diff.delta:+.4g}"
    if diff.lo is None or diff.hi is None:
        return text
    text += f" [{diff.lo:+.4g}, {diff.hi:+.4g}]"
    if diff.p_value is not None:
        text += f" p={diff.p_value:.2g}"
    return text + (f" Holm {diff.p_holm:.2g}" if diff.p_holm is not None else "")


def format_steps_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The Markdown section ``## Change from the row above`` (:func:`step_effects`, one line a
    step, :func:`format_difference` cells) with its legend; ``""`` with fewer than two model
    rows."""
    steps = step_effects(rows)
    if not steps:
        return ""
    metrics = table_metrics(rows)
    header = ["step", *(name for _, name, _ in metrics)]
    lines = [f"## {STEPS_TITLE}", "", "| " + " | ".join(header) + " |"]
    lines.append("|" + "|".join([" --- "] + [" ---: "] * (len(header) - 1)) + "|")
    for step in steps:
        name = f"{step['method']} vs {step['previous']}".replace("|", "\\|")
        cells = [format_difference(step["differences"][key]) for key, _, _ in metrics]
        lines.append("| " + " | ".join([name, *cells]) + " |")
    return "\n".join([*lines, "", STEPS_LEGEND]) + "\n"


def write_steps_csv(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """:func:`step_effects` as CSV: ``method, previous`` then per metric ``<key>_delta``,
    ``<key>_lo``, ``<key>_hi``, ``<key>_p``, ``<key>_p_holm`` (empty where undefined); written
    atomically."""
    path = Path(path)
    metrics = table_metrics(rows)
    with atomic_output(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            ["method", "previous", *(f"{k}_{s}" for k, _, _ in metrics for s in DIFF_STATS)]
        )
        for step in step_effects(rows):
            cells: list[Any] = [step["method"], step["previous"]]
            for key, _, _ in metrics:
                diff = step["differences"][key]
                values = (
                    (None,) * len(DIFF_STATS)
                    if diff is None
                    else (diff.delta, diff.lo, diff.hi, diff.p_value, diff.p_holm)
                )
                cells += [_number(v) for v in values]
            writer.writerow(cells)
    return path


def _distance(stats: MetricStats | None, target: float | None) -> MetricStats | None:
    """``stats`` as distances ``|value - target|``, the intervals mapped likewise."""
    if stats is None or target is None:
        return None

    def _map(interval: Interval | None) -> Interval | None:
        if interval is None:
            return None
        lo, hi = interval[0] - target, interval[1] - target
        if lo <= 0 <= hi:
            return 0.0, max(-lo, hi)
        return min(abs(lo), abs(hi)), max(abs(lo), abs(hi))

    return summarize([abs(v - target) for v in stats.values], [_map(i) for i in stats.intervals])


def _compare_rows(rows: Sequence[dict[str, Any]]) -> None:
    """Fill ``vs_previous`` and ``vs_best`` of every model row (see :func:`aggregate`)."""
    best = best_model_rows(rows)
    models = [i for i, row in enumerate(rows) if row["kind"] == "model"]
    for key, _, higher in METRICS:
        target = _ground_truth(rows, key) if higher is None else None
        # what is tested: the values, or for the closest-to-GT metrics |value - ground truth|
        tested = {
            i: _distance(_stats(rows[i], key), target) if higher is None else _stats(rows[i], key)
            for i in models
        }
        winner = min(best[key]) if best[key] else None
        for previous, i in zip([None, *models], models, strict=False):
            row = rows[i]
            row.setdefault("vs_previous", {})[key] = (
                compare_stats(tested[i], tested[previous], rows[previous]["method"])
                if previous is not None
                else None
            )
            row.setdefault("vs_best", {})[key] = (
                compare_stats(tested[i], tested[winner], rows[winner]["method"])
                if winner is not None and i not in best[key]
                else None
            )
        for row in rows:
            if row["kind"] != "model":
                row.setdefault("vs_previous", {})[key] = None
                row.setdefault("vs_best", {})[key] = None


def format_cell(stats: MetricStats | Stat | None) -> str:
    """``"0.6123 ± 0.0196"`` (mean ± 95% t half-width); with one seed ``"0.6123 [0.6000,
    0.6300]"`` (the job's bootstrap interval) or ``"0.6123 ± -"``; ``"-"`` without a value.

    A plain ``(mean, std)`` tuple is printed as ``mean ± std`` (no interval is known)."""
    if stats is None:
        return "-"
    if not isinstance(stats, MetricStats):
        mean, std = stats
        return f"{mean:.4f} ± {'-' if std is None else f'{std:.4f}'}"
    if stats.half_width is not None:
        return f"{stats.mean:.4f} ± {stats.half_width:.4f}"
    if stats.interval is not None:
        lo, hi = stats.interval
        return f"{stats.mean:.4f} [{lo:.4f}, {hi:.4f}]"
    return f"{stats.mean:.4f} ± -"


def _marks(row: dict[str, Any], key: str) -> str:
    previous = (row.get("vs_previous") or {}).get(key)
    best = (row.get("vs_best") or {}).get(key)
    marks = (
        NOT_SIGNIFICANT_PREVIOUS if previous is not None and previous.significant is False else ""
    )
    return marks + (NOT_SIGNIFICANT_BEST if best is not None and best.significant is False else "")


def table_cells(
    rows: Sequence[dict[str, Any]],
) -> tuple[list[tuple[str, str, bool | None]], list[list[tuple[str, bool, str]]]]:
    """The metric columns (:func:`table_metrics`) and, per row and column, ``(cell, bold,
    marks)``: :func:`format_cell`'s text, whether it is the best model row, and the
    significance marks (``"†"``, ``"≈"``, both or ``""``; see :data:`LEGEND`)."""
    metrics = table_metrics(rows)
    best = best_model_rows(rows)
    cells = [
        [
            (format_cell(_stats(row, key) or row.get(key)), i in best[key], _marks(row, key))
            for key, _, _ in metrics
        ]
        for i, row in enumerate(rows)
    ]
    return metrics, cells


def format_markdown(rows: Sequence[dict[str, Any]], title: str, notes: Sequence[str]) -> str:
    """The Markdown report: ``# title``, the table, then ``notes`` as a bullet list.

    ``rows`` are :func:`aggregate`'s. The table is
    ``| method | FGD ↓ | BeatAlign ↑ | Diversity ↑ | MSE ↓ [| Jitter →GT | Fingertip jitter
    →GT] | seeds |`` with :func:`format_cell` cells; the best model row per metric
    (:func:`best_model_rows`) is bold, followed by the significance marks of
    :func:`table_cells`; baseline labels are italic.
    """
    metrics, cells = table_cells(rows)
    header = ["method", *(name for _, name, _ in metrics), "seeds"]
    lines = [f"# {title}", "", "| " + " | ".join(header) + " |"]
    lines.append("|" + "|".join([" --- "] + [" ---: "] * (len(header) - 1)) + "|")
    for row, row_cells in zip(rows, cells, strict=True):
        method = row["method"].replace("|", "\\|")
        line = [f"*{method}*" if row["kind"] == "baseline" else method]
        for text, bold, marks in row_cells:
            text = f"**{text}**" if bold else text
            line.append(f"{text} {marks}" if marks else text)
        line.append(str(row["seeds"]))
        lines.append("| " + " | ".join(line) + " |")
    if notes:
        lines += ["", "Notes:", "", *(f"- {note}" for note in notes)]
    return "\n".join(lines) + "\n"


def legend(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The legend of the table of ``rows``: :data:`LEGEND`, and the closest-to-ground-truth rule
    when a jitter column is shown."""
    closest = [name for _, name, higher in table_metrics(rows) if higher is None]
    lines = list(LEGEND_LINES)
    if closest:
        lines.append(CLOSEST_LEGEND.format(names=" and ".join(closest)))
    return lines


def _paths(paths: Sequence[Path | None], root: Path) -> str:
    return ", ".join(f"`{_relative(p, root)}`" for p in paths if p is not None)


def evaluation_settings(results: Iterable[dict[str, Any]], split: str = "test") -> dict[str, Any]:
    """How the jobs were evaluated, from their split metrics (the split :func:`aggregate` uses):
    ``{"protocol": Counter, "bootstrap": Counter, "fgd_rows": Counter, "jobs": int}`` (the
    interval settings come from the split's ``bootstrap`` dict, or ``interval``), each
    counter mapping a value (the ``bootstrap`` dicts as sorted JSON) to the number of jobs
    recording it (the bootstrap's resampling ``seed`` left out); jobs whose results.json predates
    these keys are not counted."""
    settings: dict[str, Any] = {
        "protocol": Counter(),
        "bootstrap": Counter(),
        "fgd_rows": Counter(),
        "fgd_ruler": Counter(),
    }
    jobs = 0
    for result in results:
        name, metrics = _split_of(result, split)
        if name is None:
            continue
        jobs += 1
        if isinstance(metrics.get("protocol"), str):
            settings["protocol"][metrics["protocol"]] += 1
        described = metrics.get("bootstrap")
        if not isinstance(described, dict):  # some writers name it "interval"
            described = metrics.get("interval")
        if isinstance(described, dict):
            # the resampling seed does not change what the intervals mean: not compared
            bootstrap = {k: v for k, v in described.items() if k != "seed"}
            settings["bootstrap"][json.dumps(bootstrap, sort_keys=True)] += 1
        rows = metrics.get("fgd_rows")
        if isinstance(rows, int) and not isinstance(rows, bool):
            settings["fgd_rows"][rows] += 1
        ruler = fgd_ruler_label(metrics.get("fgd_evaluator"))
        if ruler:
            settings["fgd_ruler"][ruler] += 1
    settings["jobs"] = jobs
    return settings


def _bootstrap_text(settings: str) -> str:
    data = json.loads(settings)
    confidence = data.get("confidence")
    level = f"{100 * confidence:g}% " if isinstance(confidence, (int, float)) else ""
    method = str(data.get("method") or "")
    if method in ("", "BCa", "percentile", "basic"):  # scipy.stats.bootstrap's methods
        method = f"{method} bootstrap".strip()
    text = f"{level}{method}"
    if data.get("unit"):
        text += f" over {data['unit']} of the recordings"
    extra = [f"{data[k]} {k}" for k in ("blocks", "resamples") if data.get(k) is not None]
    if data.get("fgd_method"):
        extra.append(f"FGD: {data['fgd_method']}")
    return text + (f" ({', '.join(extra)})" if extra else "")


def _settings_note(settings: dict[str, Any]) -> str | None:
    """One sentence on the evaluation protocol, bootstrap and FGD row count of the jobs."""
    parts = []
    jobs = settings.get("jobs", 0)

    def _counted(counter: Counter, render) -> str:
        if len(counter) == 1:
            (value,) = counter
            unrecorded = jobs - counter[value]
            return render(value) + (f" (not recorded by {unrecorded} job(s))" if unrecorded else "")
        listed = ", ".join(f"{render(v)} ({n} job(s))" for v, n in sorted(counter.items()))
        return f"differs between jobs: {listed}"

    if settings["protocol"]:
        text = _counted(settings["protocol"], lambda v: f"`{v}`")
        parts.append(f"evaluation protocol {text}")
    if settings["bootstrap"]:
        parts.append("per-job intervals: " + _counted(settings["bootstrap"], _bootstrap_text))
    if settings["fgd_rows"]:
        parts.append("FGD feature rows: " + _counted(settings["fgd_rows"], str))
    if settings.get("fgd_ruler"):
        parts.append("FGD measured by " + _counted(settings["fgd_ruler"], str))
    if not parts:
        return None
    keys = ("protocol", "bootstrap", "fgd_rows", "fgd_ruler")
    mixed = any(len(settings.get(k) or ()) > 1 for k in keys)
    warning = "; rows evaluated differently are not comparable" if mixed else ""
    return "; ".join(parts) + warning + "."


def _seeds_note(rows: Sequence[dict[str, Any]]) -> str | None:
    models = [r for r in rows if r["kind"] == "model"]
    if not models:
        return None
    counts = {r["seeds"] for r in models}
    if len(counts) == 1:
        return f"seeds per model row: {counts.pop()} (every row)."
    listed = ", ".join(f"{r['method']} {r['seeds']}" for r in models)
    return f"seeds per model row: {listed}."


def _notes(
    rows: Sequence[dict[str, Any]],
    missing: Sequence[Path],
    root: Path,
    split: str,
    settings: dict[str, Any] | None = None,
    diverged: Sequence[dict[str, Any]] = (),
) -> list[str]:
    other = next(s for s in SPLITS if s != split)
    notes = []
    seeds = _seeds_note(rows)
    if seeds:
        notes.append(seeds)
    if settings:
        evaluation = _settings_note(settings)
        if evaluation:
            notes.append(evaluation)
    if missing:
        notes.append(
            f"{len(missing)} job(s) without results.json (failed or unfinished), not in the "
            f"table: {_paths(missing, root)}"
        )
    if diverged:
        listed = "; ".join(
            f"{_paths([r['job_dir']], root)} at step {(r.get('diverged') or {}).get('step', '?')} "
            f"({', '.join((r.get('diverged') or {}).get('terms') or ['?'])})"
            for r in diverged
        )
        notes.append(
            f"{len(diverged)} job(s) diverged (a loss not finite), not in the table: {listed}"
        )
    gt = next((r for r in rows if r["method"] == "ground truth"), None)
    if gt is not None and gt["fgd"] is not None:
        notes.append(
            "ground-truth FGD is `gt_fgd`: the real motion of the split scored by the FGD "
            "evaluator against its reference statistics (not 0 by construction)."
        )
    for row in rows:
        if row["fallback"]:
            notes.append(
                f"{row['method']}: no {split} split in {_paths(row['fallback'], root)}; "
                f"their {other} metrics are used."
            )
        if row["skipped"]:
            notes.append(
                f"{row['method']}: neither test nor val metrics in "
                f"{_paths(row['skipped'], root)}; skipped."
            )
        seeds = [s for s in row["seed_values"] if s is not None]
        if row["kind"] == "model" and len(set(seeds)) < len(seeds):
            notes.append(f"{row['method']}: repeated seeds {sorted(seeds)} (reruns?).")
        if row["missing_values"]:
            counts = ", ".join(f"{key} in {n}" for key, n in row["missing_values"].items())
            notes.append(f"{row['method']}: values missing (of {row['seeds']} job(s)): {counts}.")
    return notes


@dataclass
class Report:
    """An aggregated multirun: what :func:`write_report` writes and ``globaldiff-report`` prints.

    ``rows`` are :func:`aggregate`'s, ``notes`` plain Markdown sentences (seeds per row, the
    evaluation settings, missing jobs, split fallbacks, ...), ``missing`` the job folders without
    ``results.json``. The Markdown adds :func:`legend` before the notes.
    """

    multirun_dir: Path
    split: str
    rows: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)
    missing: list[Path] = field(default_factory=list)

    @property
    def title(self) -> str:
        return f"Ablation on the {self.split} split: {self.multirun_dir}"

    @property
    def legend(self) -> list[str]:
        return legend(self.rows)

    def markdown(self) -> str:
        """The table with its legend and notes, then :func:`format_steps_markdown`."""
        table = format_markdown(self.rows, self.title, [*self.legend, *self.notes])
        steps = format_steps_markdown(self.rows)
        return f"{table}\n{steps}" if steps else table

    def write(self, out_dir: str | Path | None = None) -> dict[str, Path]:
        """Write ``ablation.md``, ``ablation.csv``, ``ablation.png`` and ``ablation_steps.csv``
        (:func:`write_steps_csv`), each atomically, to ``out_dir`` (default: the multirun
        directory); returns ``{"markdown", "csv", "png", "steps_csv"}`` -> path."""
        out = Path(out_dir) if out_dir is not None else self.multirun_dir
        paths = {kind: out / name for kind, name in OUTPUT_NAMES.items()}
        with atomic_output(paths["markdown"]) as tmp:
            tmp.write_text(self.markdown(), encoding="utf-8")
        write_csv(self.rows, paths["csv"])
        plot_rows(self.rows, paths["png"], title=self.title)
        write_steps_csv(self.rows, paths["steps_csv"])
        return paths


def csv_columns(metrics: Iterable[tuple[str, str, bool | None]] | None = None) -> list[str]:
    """``method, split, seeds`` then, per metric (default: the core four), ``<key>_<stat>``
    for each of :data:`CSV_STATS` (``<key>_gt_gap`` after them for the jitter metrics)."""
    metrics = METRICS[:4] if metrics is None else metrics
    columns = ["method", "split", "seeds"]
    for key, _, higher in metrics:
        columns += [f"{key}_{stat}" for stat in CSV_STATS]
        if higher is None:
            columns.append(f"{key}_gt_gap")
    return columns


CSV_COLUMNS = tuple(csv_columns())


def _number(value: float | int | None) -> str:
    return "" if value is None else repr(value)


def _significant(comparison: Comparison | None) -> str:
    if comparison is None or comparison.significant is None:
        return ""
    return "yes" if comparison.significant else "no"


def write_csv(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """One line per table row, columns :func:`csv_columns` of the table's metrics.

    Per metric: ``mean``, ``std`` (ddof=1), ``n``, ``half_width`` (95% t half-width over
    seeds), ``lo``/``hi`` (the interval the table shows: ``mean ± half_width``, or the job's
    own interval for one seed), ``interval`` (``t``, ``job`` or empty),
    ``boot_half_width`` (the mean half-width of the jobs' own intervals), ``p_prev``/``p_best`` (Welch's
    p-value against the model row above / the best row, or ``overlap``/``no overlap`` where a
    row has one seed) and ``sig_prev``/``sig_best`` (``yes``/``no``, whether the difference is
    significant); ``gt_gap`` (jitter only): ``|mean - ground truth|``. Empty cells where a value
    does not apply."""
    path = Path(path)
    metrics = table_metrics(rows)
    with atomic_output(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(csv_columns(metrics))
        for row in rows:
            cells: list[Any] = [row["method"], row["split"], row["seeds"]]
            for key, _, higher in metrics:
                stats = _stats(row, key)
                previous = (row.get("vs_previous") or {}).get(key)
                best = (row.get("vs_best") or {}).get(key)
                if stats is None:
                    cells += [""] * 8
                else:
                    interval = stats.interval or (None, None)
                    cells += [
                        repr(stats.mean), _number(stats.std), stats.n, _number(stats.half_width),
                        _number(interval[0]), _number(interval[1]), stats.interval_kind or "",
                        _number(stats.boot_half_width),
                    ]  # fmt: skip
                cells += [
                    previous.csv_value() if previous else "", _significant(previous),
                    best.csv_value() if best else "", _significant(best),
                ]  # fmt: skip
                if higher is None:
                    target = _ground_truth(rows, key)
                    gap = None if stats is None or target is None else abs(stats.mean - target)
                    cells.append(_number(gap))
            writer.writerow(cells)
    return path


def plot_caption(rows: Sequence[dict[str, Any]]) -> str:
    """The plot's line on what its error bars are."""
    models = [r for r in rows if r["kind"] == "model"]
    kinds = {
        r["method"]: {(s.interval_kind if (s := _stats(r, k)) else "") for k, _, _ in METRICS}
        for r in models
    }
    text = "error bars: 95% confidence interval of the mean across seeds (Student t)"
    single = [m for m, k in kinds.items() if "job" in k]
    if single:
        text += f"; one-seed rows ({', '.join(single)}): the job's own interval over test blocks"
    if any(None in k for k in kinds.values()):
        text += "; no bar for a one-seed value without one"
    return text


def plot_rows(rows: Sequence[dict[str, Any]], path: str | Path, title: str = "") -> Path:
    """A bar chart per metric, one bar per model row with its 95% interval (as in the table) as
    error bar; the baselines are horizontal lines (ground truth dashed: the target of the jitter
    metrics). A caption line (:func:`plot_caption`) says what the bars are. Saved atomically;
    the format follows the suffix."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    metrics = table_metrics(rows)
    models = [r for r in rows if r["kind"] == "model"]
    baselines = [r for r in rows if r["kind"] == "baseline"]
    styles = {"ground truth": ("black", "--"), "random clip": ("tab:gray", ":")}
    width = max(10.0, 2.2 * len(metrics), 1.2 * len(models) * len(metrics) / 2)
    figure = Figure(figsize=(width, 4.8), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(1, len(metrics), squeeze=False)[0]
    x = np.arange(len(models))
    for ax, (key, name, _) in zip(axes, metrics, strict=True):
        stats = [_stats(r, key) for r in models]
        means = [s.mean if s is not None else np.nan for s in stats]
        errors = np.zeros((2, len(models)))
        for j, s in enumerate(stats):
            if s is not None and s.interval is not None:
                errors[:, j] = s.mean - s.interval[0], s.interval[1] - s.mean
        colours = [f"C{i % 10}" for i in range(len(models))]
        ax.bar(x, means, yerr=errors, capsize=4, color=colours)
        for row in baselines:
            if row.get(key) is not None:
                color, style = styles.get(row["method"], ("tab:brown", "-."))
                ax.axhline(row[key][0], color=color, linestyle=style, label=row["method"])
        if not any(np.isfinite(means)):
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(name)
        ax.set_xticks(x, [r["method"] for r in models], rotation=30, ha="right")
    legend_lines: dict[str, Any] = {}  # one legend for the whole figure: label -> line
    for ax in axes:
        legend_lines.update(zip(*reversed(ax.get_legend_handles_labels()), strict=True))
    if legend_lines:
        figure.legend(
            legend_lines.values(), legend_lines.keys(), loc="outside lower center",
            ncols=len(legend_lines), fontsize="small", frameon=False,
        )  # fmt: skip
    caption = textwrap.fill(plot_caption(rows), width=int(11 * width))  # about 11 chars/inch
    figure.suptitle(f"{title}\n{caption}" if title else caption, fontsize="medium")
    path = Path(path)
    with atomic_output(path) as tmp:
        figure.savefig(tmp, dpi=120, format=path.suffix.lstrip(".") or "png")
    return path


def build_report(multirun_dir: str | Path, split: str = "test") -> Report:
    """Collect and aggregate ``multirun_dir`` on ``split`` (see :func:`collect_results`,
    :func:`aggregate`); nothing is written."""
    root = Path(multirun_dir)
    results, missing = collect_results(root)
    # A job that diverged wrote a results.json with no scores (globaldiff.training): listed apart.
    diverged = [r for r in results if r.get("status") == "diverged"]
    results = [r for r in results if r.get("status") != "diverged"]
    rows = aggregate(results, split)
    settings = evaluation_settings(results, split)
    notes = _notes(rows, missing, root, split, settings, diverged)
    return Report(root, split, rows, notes, missing)


def write_report(
    multirun_dir: str | Path, out_dir: str | Path | None = None, split: str = "test"
) -> dict[str, Path]:
    """Aggregate ``multirun_dir`` and write ``ablation.md``, ``ablation.csv``, ``ablation.png``
    and ``ablation_steps.csv`` into ``out_dir`` (default: ``multirun_dir``).

    Returns ``{"markdown": path, "csv": path, "png": path, "steps_csv": path}``. Raises as
    :func:`collect_results` does.
    """
    return build_report(multirun_dir, split).write(out_dir)


# --------------------------------------------------------------------------- one evaluation's table
# The table of one evaluation (results.md of a job, globaldiff-eval's output): one row per metric,
# one column per source. The ablation table above aggregates many such evaluations.
_ROWS = tuple((source.label, source.prefix) for source in SOURCES)
_COLUMNS = tuple((m.key, m.summary_header) for m in CATALOG_METRICS)
_PART_COLUMNS = frozenset(m.key for m in CATALOG_METRICS if m.part)


def _cell(results: dict[str, Any], key: str, markdown: bool = False) -> str:
    value = results.get(key)
    if value is None:
        return "-"
    ci = results.get(f"{key}_ci")
    if not ci:
        return f"{value:.4f}"
    return f"{value:.4f} [{ci[0]:.4f}, {ci[1]:.4f}]"


def _title(results: dict[str, Any]) -> str:
    sequences, frames = (int(results.get(k) or 0) for k in ("num_sequences", "num_frames"))
    parts = [f"{results.get('split', '')}: {sequences} sequences, {frames} frames"]
    if results.get("fgd_rows") is not None:
        parts.append(f"{results['fgd_rows']} FGD rows")
    if results.get("protocol"):
        parts.append(f"protocol {results['protocol']}")
    ruler = fgd_ruler_label(results.get("fgd_evaluator"))
    if ruler:
        parts.append(f"FGD: {ruler}")
    return ", ".join(parts)


def fgd_ruler_label(ruler: dict[str, Any] | None) -> str:
    """Which evaluator and protocol measured FGD, in a few words: ``EMAGE AESKConv_240_100
    (emage protocol, sha256 1a2b3c4d)``, ``shipped ruler synthetic-v2 (sha256 ...)``, or
    ``project evaluator``."""
    if not ruler:
        return ""
    digest = f", sha256 {ruler['sha256'][:8]}" if ruler.get("sha256") else ""
    if ruler.get("evaluator") == "emage":
        return f"EMAGE AESKConv_240_100 ({ruler.get('protocol')} protocol{digest})"
    if ruler.get("ruler"):
        return f"shipped ruler {ruler['ruler']}{digest}"
    return f"project evaluator{digest}"


def _rows(results: dict[str, Any]):
    for label, prefix in _ROWS:
        if prefix and not any(f"{prefix}{key}" in results for key, _ in _COLUMNS):
            continue
        yield label, [_cell(results, f"{prefix}{key}") for key, _ in _columns(results)]


def _columns(results: dict[str, Any]) -> list[tuple[str, str]]:
    """:data:`_COLUMNS`, less the per-part FGD columns of an evaluation without part evaluators."""
    return [(k, n) for k, n in _COLUMNS if k not in _PART_COLUMNS or k in results]


def _note(results: dict[str, Any]) -> str:
    info = results.get("interval") or {}
    if not info:
        return ""
    confidence = round(100 * float(info.get("confidence", 0.95)))
    return (
        f"[lo, hi]: {confidence}% intervals, {info.get('method', 'jackknife')} over "
        f"{info.get('blocks')} {info.get('unit', 'blocks')} (FGD: {info.get('fgd_method', 'jackknife')})"
    )


def print_results(results: dict[str, Any]) -> None:
    """The results as a table: one row per metric, one column per source (the model, ground
    truth and the baselines), each value with its 95% interval."""
    from rich.console import Console
    from rich.table import Table

    sources = [
        (label, prefix)
        for label, prefix in _ROWS
        if not prefix or any(f"{prefix}{key}" in results for key, _ in _COLUMNS)
    ]
    table = Table(title=_title(results), caption=_note(results) or None)
    table.add_column("", no_wrap=True)
    for label, _ in sources:
        table.add_column(label, justify="right", no_wrap=True)
    for key, name in _COLUMNS:
        if not any(f"{prefix}{key}" in results for _, prefix in sources):
            continue
        table.add_row(name, *(_cell(results, f"{prefix}{key}") for _, prefix in sources))
    # Wide enough for every cell on one line, whatever the terminal (logs, CI, notebooks).
    Console(width=max(120, 24 + 32 * len(sources))).print(table)


def results_markdown(results: dict[str, Any], split: str = "") -> str:
    """The table of :func:`print_results` as Markdown."""
    lines = [
        f"### {_title({**results, 'split': split or results.get('split', '')})}",
        "",
        "| | " + " | ".join(name for _, name in _columns(results)) + " |",
        "|---|" + "---|" * len(_columns(results)),
    ]
    for label, cells in _rows(results):
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    note = _note(results)
    if note:
        lines += ["", note]
    return "\n".join(lines) + "\n"
