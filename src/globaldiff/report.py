"""Aggregate an ablation multirun into the paper's table (``globaldiff-report``).

A Hydra multirun directory (``outputs/multirun/<date>_<time>/``) holds one folder per job; every
finished ``globaldiff-train`` job wrote ``<job dir>/results.json`` with its configuration
(``ablation_label``, ``representation``, ``loss``, ``seed``, ...) and its evaluation metrics per
split under ``splits``. Jobs are grouped into table rows by configuration, ignoring the seed, and
each row gets the mean and sample standard deviation over its seeds::

    from globaldiff.report import write_report

    paths = write_report("outputs/multirun/2026-12-13_10-00-00", split="test")
    # {"markdown": .../ablation.md, "csv": .../ablation.csv, "png": .../ablation.png}

or from the shell ``globaldiff-report outputs/multirun/2026-12-13_10-00-00 [--split val]``.

The steps are also available one by one: :func:`collect_results` (read the files),
:func:`aggregate` (the table rows), :func:`format_markdown`, :func:`build_report` (rows, title and
notes together) and :meth:`Report.write`. Neither torch nor lightning is imported here.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .utils.io import atomic_output

__all__ = [
    "LEGEND",
    "METRICS",
    "PAPER_ROWS",
    "Report",
    "aggregate",
    "best_model_rows",
    "build_report",
    "collect_results",
    "derive_label",
    "format_cell",
    "format_markdown",
    "write_report",
]

SPLITS = ("test", "val")
# (key in results.json, table header, True when higher is better)
METRICS: tuple[tuple[str, str, bool], ...] = (
    ("fgd", "FGD ↓", False),
    ("beat_align", "BeatAlign ↑", True),
    ("diversity", "Diversity ↑", True),
    ("face_mse", "MSE ↓", False),
)
# The paper's ablation rows, in the paper's order; other rows follow, sorted by label.
PAPER_ROWS = (
    "local",
    "global",
    "global + L_j",
    "global + L_j + L_s",
    "global + L_j + L_s + L_m",
)
# Baseline rows: (label, key prefix in a split's metrics), drawn above the model rows.
BASELINES = (("ground truth", "gt_"), ("random clip", "random_clip_"), ("mean pose", "mean_pose_"))
# Loss weights that switch a term into a derived label, in label order.
# L_simple and L_pos are on in every ablation row; the rows differ in the multi-level constraints.
LOSS_TERMS = (("anchor", "L_j"), ("angular", "L_s"), ("latent", "L_m"))
CSV_COLUMNS = (
    "method",
    "split",
    "seeds",
    *(f"{key}_{stat}" for key, _, _ in METRICS for stat in ("mean", "std")),
)
LEGEND = (
    "mean ± sample standard deviation (ddof=1) over seeds; `± -` where there is one seed; "
    "**bold**: the best model row per metric; *italic*: baselines (mean over all jobs)."
)
OUTPUT_NAMES = {"markdown": "ablation.md", "csv": "ablation.csv", "png": "ablation.png"}

Stat = tuple[float, float | None]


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
      ``results.json`` at or below them: failed or unfinished jobs, sorted likewise.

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
    missing = [job for job in job_dirs if not any(d == job or job in d.parents for d in done)]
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


def _stat(values: Sequence[float]) -> Stat | None:
    """``(mean, sample std)``; the std is ``None`` for a single value, all ``None`` for none."""
    if not values:
        return None
    array = np.asarray(values, dtype=np.float64)
    std = float(array.std(ddof=1)) if len(array) > 1 else None
    return float(array.mean()), std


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
         "job_dirs": [Path], "seed_values": [seed or None], "fallback": [Path],
         "skipped": [Path], "missing_values": {metric: count}}

    ``std`` is the sample standard deviation over seeds (ddof=1), ``None`` with a single value;
    a metric is ``None`` when no job of the row has it. ``seeds`` counts the jobs that
    contributed; ``split`` names the split(s) they used, ``"test+val"`` when mixed.
    ``fallback`` lists the jobs that had no ``split`` and used the other split, ``skipped``
    those with neither, ``missing_values`` how many contributing jobs lacked each metric (only
    non-zero counts). Non-finite values count as missing.

    Rows come in this order: the baselines (``"ground truth"``, then ``"random clip"`` and
    ``"mean pose"`` where their ``random_clip_*``/``mean_pose_*`` keys exist), each the mean
    over all jobs of the ``gt_*``/... keys (ground truth has no MSE; its FGD comes from
    ``gt_fgd`` when present); then the model rows (one per :func:`derive_label`), the paper's
    :data:`PAPER_ROWS` first in the paper's order, then any others sorted by label.
    """
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    groups: dict[str, list[dict[str, Any]]] = {}
    for result in results:
        groups.setdefault(derive_label(result), []).append(result)

    def _row(method: str, kind: str, jobs: list[dict[str, Any]], prefix: str) -> dict[str, Any]:
        row: dict[str, Any] = {
            "method": method, "kind": kind, "job_dirs": [], "seed_values": [], "fallback": [],
            "skipped": [], "missing_values": {},
        }  # fmt: skip
        columns: dict[str, list[float]] = {key: [] for key, _, _ in METRICS}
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
            for key, _, _ in METRICS:
                if prefix == "gt_" and key == "face_mse":
                    continue  # the ground truth's face error is 0 by definition
                value = _value(metrics, prefix + key)
                if value is None:
                    row["missing_values"][key] = row["missing_values"].get(key, 0) + 1
                else:
                    columns[key].append(value)
        row["seeds"] = len(row["job_dirs"])
        row["split"] = "+".join(s for s in SPLITS if s in names) or split
        for key, _, _ in METRICS:
            row[key] = _stat(columns[key])
        if prefix == "gt_":
            row["missing_values"].pop("fgd", None)  # gt_fgd is optional
        return row

    every_job = [job for jobs in groups.values() for job in jobs]
    used: list[tuple[str, dict[str, Any]]] = []  # (split, metrics) of every usable job
    for job in every_job:
        name, metrics = _split_of(job, split)
        if name is not None:
            used.append((name, metrics))
    baselines = []
    for method, prefix in BASELINES:
        present = any(
            _value(metrics, prefix + key) is not None
            for _, metrics in used
            for key, _, _ in METRICS
        )
        if present or prefix == "gt_":
            row = _row(method, "baseline", every_job, prefix)
            row["fallback"], row["skipped"] = [], []  # reported once, on the model rows
            if prefix != "gt_":
                row["missing_values"] = {}
            baselines.append(row)
    models = [_row(label, "model", groups[label], "") for label in sorted(groups, key=_row_order)]
    return baselines + models


def best_model_rows(rows: Sequence[dict[str, Any]]) -> dict[str, set[int]]:
    """For each metric, the indices (into ``rows``) of the best model rows by mean.

    Lower is better for FGD and MSE, higher for BeatAlign and Diversity (see :data:`METRICS`);
    ties are all best. A metric gets no best unless at least two model rows have a value.
    """
    best: dict[str, set[int]] = {}
    for key, _, higher in METRICS:
        candidates = [
            (i, row[key][0])
            for i, row in enumerate(rows)
            if row["kind"] == "model" and row.get(key) is not None
        ]
        if len(candidates) < 2:
            best[key] = set()
            continue
        target = (max if higher else min)(v for _, v in candidates)
        best[key] = {i for i, v in candidates if math.isclose(v, target, rel_tol=1e-12)}
    return best


def format_cell(stat: Stat | None) -> str:
    """``"0.6123 ± 0.0100"``; ``"0.6123 ± -"`` with one seed; ``"-"`` without a value."""
    if stat is None:
        return "-"
    mean, std = stat
    return f"{mean:.4f} ± {'-' if std is None else f'{std:.4f}'}"


def format_markdown(rows: Sequence[dict[str, Any]], title: str, notes: Sequence[str]) -> str:
    """The Markdown report: ``# title``, the table, then ``notes`` as a bullet list.

    ``rows`` are :func:`aggregate`'s. The table is
    ``| method | FGD ↓ | BeatAlign ↑ | Diversity ↑ | MSE ↓ | seeds |`` with ``mean ± std``
    cells; the best model row per metric (:func:`best_model_rows`) is bold, baseline labels are
    italic.
    """
    best = best_model_rows(rows)
    header = ["method", *(name for _, name, _ in METRICS), "seeds"]
    lines = [f"# {title}", "", "| " + " | ".join(header) + " |"]
    lines.append("|" + "|".join([" --- "] + [" ---: "] * (len(header) - 1)) + "|")
    for i, row in enumerate(rows):
        method = row["method"].replace("|", "\\|")
        cells = [f"*{method}*" if row["kind"] == "baseline" else method]
        for key, _, _ in METRICS:
            cell = format_cell(row.get(key))
            cells.append(f"**{cell}**" if i in best[key] else cell)
        cells.append(str(row["seeds"]))
        lines.append("| " + " | ".join(cells) + " |")
    if notes:
        lines += ["", "Notes:", "", *(f"- {note}" for note in notes)]
    return "\n".join(lines) + "\n"


def _paths(paths: Sequence[Path | None], root: Path) -> str:
    return ", ".join(f"`{_relative(p, root)}`" for p in paths if p is not None)


def _notes(
    rows: Sequence[dict[str, Any]], missing: Sequence[Path], root: Path, split: str
) -> list[str]:
    other = next(s for s in SPLITS if s != split)
    notes = []
    if missing:
        notes.append(
            f"{len(missing)} job(s) without results.json (failed or unfinished), not in the "
            f"table: {_paths(missing, root)}"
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

    ``rows`` are :func:`aggregate`'s, ``notes`` plain Markdown sentences (missing jobs, split
    fallbacks, ...), ``missing`` the job folders without ``results.json``. The Markdown adds
    :data:`LEGEND` before the notes.
    """

    multirun_dir: Path
    split: str
    rows: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)
    missing: list[Path] = field(default_factory=list)

    @property
    def title(self) -> str:
        return f"Ablation on the {self.split} split: {self.multirun_dir}"

    def markdown(self) -> str:
        return format_markdown(self.rows, self.title, [LEGEND, *self.notes])

    def write(self, out_dir: str | Path | None = None) -> dict[str, Path]:
        """Write ``ablation.md``, ``ablation.csv`` and ``ablation.png`` (each atomically) to
        ``out_dir`` (default: the multirun directory); returns ``{"markdown", "csv", "png"}``
        -> path."""
        out = Path(out_dir) if out_dir is not None else self.multirun_dir
        paths = {kind: out / name for kind, name in OUTPUT_NAMES.items()}
        with atomic_output(paths["markdown"]) as tmp:
            tmp.write_text(self.markdown(), encoding="utf-8")
        write_csv(self.rows, paths["csv"])
        plot_rows(self.rows, paths["png"], title=self.title)
        return paths


def write_csv(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """One line per row: :data:`CSV_COLUMNS`; empty cells for missing values (and for the std
    of single-seed rows)."""
    path = Path(path)
    with atomic_output(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for row in rows:
            cells: list[Any] = [row["method"], row["split"], row["seeds"]]
            for key, _, _ in METRICS:
                stat = row.get(key)
                mean, std = stat if stat is not None else (None, None)
                cells += ["" if mean is None else repr(mean), "" if std is None else repr(std)]
            writer.writerow(cells)
    return path


def plot_rows(rows: Sequence[dict[str, Any]], path: str | Path, title: str = "") -> Path:
    """A bar chart per metric, one bar per model row with the std as error bar; the baselines
    are horizontal lines (ground truth dashed). Saved atomically; the format follows the suffix."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    models = [r for r in rows if r["kind"] == "model"]
    baselines = [r for r in rows if r["kind"] == "baseline"]
    styles = {"ground truth": ("black", "--"), "random clip": ("tab:gray", ":")}
    width = max(10.0, 1.2 * len(models) * len(METRICS) / 2)
    figure = Figure(figsize=(width, 4.5), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(1, len(METRICS), squeeze=False)[0]
    x = np.arange(len(models))
    for ax, (key, name, _) in zip(axes, METRICS, strict=True):
        means = [r[key][0] if r[key] is not None else np.nan for r in models]
        stds = [r[key][1] if r[key] is not None and r[key][1] is not None else 0 for r in models]
        ax.bar(x, means, yerr=stds, capsize=4, color=[f"C{i % 10}" for i in range(len(models))])
        for row in baselines:
            if row[key] is not None:
                color, style = styles.get(row["method"], ("tab:brown", "-."))
                ax.axhline(row[key][0], color=color, linestyle=style, label=row["method"])
        if not any(np.isfinite(means)):
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(name)
        ax.set_xticks(x, [r["method"] for r in models], rotation=30, ha="right")
    legend: dict[str, Any] = {}  # one legend for the whole figure: label -> line
    for ax in axes:
        legend.update(zip(*reversed(ax.get_legend_handles_labels()), strict=True))
    if legend:
        figure.legend(
            legend.values(), legend.keys(), loc="outside lower center", ncols=len(legend),
            fontsize="small", frameon=False,
        )  # fmt: skip
    if title:
        figure.suptitle(title, fontsize="medium")
    path = Path(path)
    with atomic_output(path) as tmp:
        figure.savefig(tmp, dpi=120, format=path.suffix.lstrip(".") or "png")
    return path


def build_report(multirun_dir: str | Path, split: str = "test") -> Report:
    """Collect and aggregate ``multirun_dir`` on ``split`` (see :func:`collect_results`,
    :func:`aggregate`); nothing is written."""
    root = Path(multirun_dir)
    results, missing = collect_results(root)
    rows = aggregate(results, split)
    return Report(root, split, rows, _notes(rows, missing, root, split), missing)


def write_report(
    multirun_dir: str | Path, out_dir: str | Path | None = None, split: str = "test"
) -> dict[str, Path]:
    """Aggregate ``multirun_dir`` and write ``ablation.md``, ``ablation.csv`` and
    ``ablation.png`` into ``out_dir`` (default: ``multirun_dir``).

    Returns ``{"markdown": path, "csv": path, "png": path}``. Raises as
    :func:`collect_results` does.
    """
    return build_report(multirun_dir, split).write(out_dir)
