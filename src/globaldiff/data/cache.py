"""Preprocessed, memory-mappable per-split arrays, keyed by the config that shaped them.

Preprocessing turns each recording into frame-aligned arrays once: motion in the configured
representation ``(T, 333)``, expressions ``(T, 100)`` and audio features ``(T, F)``. Recordings of a
split are concatenated into one ``.npy`` per field, so a window is a slice of a memory map and
DataLoader workers share pages instead of copies. Per recording it also keeps the rest joints and
the recording's SMPL-X ``betas`` (for the face metrics on SMPL-X vertices, which take the
ground-truth recording's own body shape).

Layout of one cache entry ``{cache_dir}/{key}/``::

    meta.json            the config it was built from, per-split recordings and skipped files
    stats.npz            per-channel mean / std of motion, audio, expressions over *train* only
    {split}/motion.npy   (N, 333) float32      {split}/expressions.npy (N, 100) float32
    {split}/audio.npy    (N, F) float32        {split}/rest_joints.npy (R, 55, 3) float32
    {split}/betas.npy    (R, 300) float32      each recording's npz ``betas``, padded/cut to 300

``N`` is the split's total frame count and ``R`` its number of recordings. The key is a hash of
everything that changes the arrays: the cache format version (:data:`CACHE_VERSION`, bumped
whenever the layout changes, so entries written by older code are rebuilt, never read),
representation, frame rate, audio encoder and its settings, rest-joint source, and each file's
size and modification time. Window length, stride and augmentation are applied when reading and
do not key the cache. An entry is built in a temporary folder and renamed into place when
complete, so an interrupted run leaves no partial cache behind: the next run rebuilds it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..representation import MotionRepresentation
from ..utils import atomic_directory
from .audio import AudioEncoder
from .beat2 import Beat2Entry, load_recording, validate_recordings

__all__ = [
    "CACHE_VERSION",
    "MotionCache",
    "RecordingIndex",
    "SplitArrays",
    "build_cache",
    "cache_key",
]

# The layout's version, part of the key. 2: adds {split}/betas.npy.
CACHE_VERSION = 2
_FIELDS = ("motion", "expressions", "audio")
_NUM_BETAS = 300  # SMPL-X 2020 shape components, as BEAT2 stores them


@dataclass(frozen=True)
class RecordingIndex:
    """Where one recording lives inside its split's concatenated arrays."""

    id: str
    speaker: int
    start: int  # first row in the split arrays
    length: int  # frames
    wav: str  # the speech file, for sequence-level evaluation (onsets, rendering)


@dataclass(frozen=True)
class SplitArrays:
    """One split of a cache, memory-mapped read-only."""

    motion: np.ndarray  # (N, 333)
    expressions: np.ndarray  # (N, 100)
    audio: np.ndarray  # (N, F)
    rest_joints: np.ndarray  # (R, 55, 3), one per recording
    betas: np.ndarray  # (R, 300), one per recording
    recordings: tuple[RecordingIndex, ...]

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    def recording(self, index: int) -> dict[str, Any]:
        """A whole recording as tensors (copies): motion ``(T, 333)``, expressions ``(T, 100)``,
        audio ``(T, F)``, rest_joints ``(55, 3)``, betas ``(300,)`` (the recording's SMPL-X
        shape), speaker, id and wav path."""
        info = self.recordings[index]
        rows = slice(info.start, info.start + info.length)
        return {
            "id": info.id,
            "speaker": info.speaker,
            "wav": info.wav,
            "motion": torch.from_numpy(np.array(self.motion[rows])),
            "expressions": torch.from_numpy(np.array(self.expressions[rows])),
            "audio": torch.from_numpy(np.array(self.audio[rows])),
            "rest_joints": torch.from_numpy(np.array(self.rest_joints[index])),
            "betas": torch.from_numpy(np.array(self.betas[index])),
        }


class MotionCache:
    """An opened cache entry: splits, normalisation statistics and the config it was built from."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        meta_path = self.path / "meta.json"
        if not meta_path.is_file():
            raise FileNotFoundError(f"no preprocessed cache at {self.path} (meta.json missing)")
        self.meta = json.loads(meta_path.read_text())
        version = self.meta.get("config", {}).get("version")
        if version != CACHE_VERSION:
            raise ValueError(
                f"the cache at {self.path} has format version {version}, this code reads version "
                f"{CACHE_VERSION}: delete it and preprocess again (build_cache writes new entries "
                "under a new key and never reads old ones)"
            )
        with np.load(self.path / "stats.npz") as stats:
            self.stats = {k: stats[k] for k in stats.files}

    @property
    def splits(self) -> tuple[str, ...]:
        return tuple(self.meta["splits"])

    @property
    def audio_dim(self) -> int:
        return int(self.meta["audio_dim"])

    def split(self, name: str) -> SplitArrays:
        if name not in self.meta["splits"]:
            raise KeyError(
                f"split {name!r} not in the cache at {self.path}; it holds {list(self.meta['splits'])}"
            )
        folder = self.path / name
        arrays = {field: np.load(folder / f"{field}.npy", mmap_mode="r") for field in _FIELDS}
        return SplitArrays(
            rest_joints=np.load(folder / "rest_joints.npy"),
            betas=np.load(folder / "betas.npy"),
            recordings=tuple(RecordingIndex(**r) for r in self.meta["splits"][name]),
            **arrays,
        )


def _fingerprint_or_missing(path: Path) -> list[Any]:
    if not path.exists():  # reported by the checks when the cache is built
        return [str(path), None, None]
    stat = path.stat()
    return [str(path.resolve()), stat.st_size, stat.st_mtime_ns]


def cache_key(config: Mapping[str, Any]) -> str:
    """A short stable hash of a JSON-serialisable config."""
    blob = json.dumps(config, sort_keys=True, default=str).encode()
    return hashlib.sha1(blob).hexdigest()[:16]


def build_cache(
    cache_dir: str | Path,
    entries: Sequence[Beat2Entry],
    representation: MotionRepresentation,
    audio_encoder: AudioEncoder,
    rest_joints: Mapping[int, np.ndarray] | np.ndarray,
    fps: float = 30.0,
    duration_tolerance_s: float = 1.0,
    resample: bool = False,
    skip_bad: bool = False,
    rest_joint_source: str = "neutral",
    progress: bool = True,
) -> MotionCache:
    """Open the cache entry for this config, checking the files and building it if it is missing.

    ``rest_joints`` is a per-speaker table or one ``(55, 3)`` array for everyone. The key needs only
    file sizes and times, so an existing entry opens without reading any recording; bad files are
    checked (and, with ``skip_bad``, skipped and listed in ``meta.json``) when building.
    """
    config = {
        "version": CACHE_VERSION,
        "representation": representation.kind,
        "fps": fps,
        "audio": audio_encoder.cache_key(),
        "sample_rate": audio_encoder.sample_rate,
        "duration_tolerance_s": duration_tolerance_s,
        "resample": resample,
        "skip_bad": skip_bad,
        "rest_joints": rest_joint_source,
        "files": [
            [e.id, e.split, *_fingerprint_or_missing(e.npz), *_fingerprint_or_missing(e.wav)]
            for e in entries
        ],
    }
    final = Path(cache_dir) / cache_key(config)
    if (final / "meta.json").is_file():
        return MotionCache(final)
    recordings, skipped = validate_recordings(
        entries, fps, duration_tolerance_s, resample, skip_bad
    )

    def rest_of(speaker: int, entry: Beat2Entry) -> np.ndarray:
        if isinstance(rest_joints, np.ndarray):
            return rest_joints
        if speaker not in rest_joints:
            raise KeyError(
                f"no rest joints for speaker {speaker} ({entry.id}) in {rest_joint_source}; "
                f"it has speakers {sorted(rest_joints)}"
            )
        return rest_joints[speaker]

    load = {
        "fps": fps,
        "sample_rate": audio_encoder.sample_rate,
        "duration_tolerance_s": duration_tolerance_s,
        "resample": resample,
    }
    try:
        with atomic_directory(final) as staging:
            meta_splits = _write_splits(
                staging, recordings, representation, audio_encoder, rest_of, load, progress
            )
            stats_split = "train" if "train" in meta_splits else next(iter(meta_splits))
            np.savez(staging / "stats.npz", **_statistics(staging / stats_split))
            meta = {
                "config": config,
                "splits": meta_splits,
                "stats_split": stats_split,
                "audio_dim": audio_encoder.dim,
                "skipped": [{"id": e.id, "reason": m} for e, m in skipped],
            }
            (staging / "meta.json").write_text(json.dumps(meta, indent=1))
    except FileExistsError:
        if not (final / "meta.json").is_file():  # not a concurrent builder that won the race
            raise
    return MotionCache(final)


def _write_splits(
    staging: Path,
    recordings: Sequence[tuple[Beat2Entry, int]],
    representation: MotionRepresentation,
    audio_encoder: AudioEncoder,
    rest_of: Callable[[int, Beat2Entry], np.ndarray],
    load: dict[str, Any],
    progress: bool,
) -> dict[str, list[dict[str, Any]]]:
    """Preprocess every recording into ``staging/{split}/*.npy``; returns the recording index."""
    fps = load["fps"]
    split_names = sorted({e.split for e, _ in recordings}, key=("train", "val", "test").index)
    dims = {"motion": representation.dim, "expressions": 100, "audio": audio_encoder.dim}
    index: dict[str, list[dict[str, Any]]] = {}
    bar = _progress(sum(frames for _, frames in recordings), fps, progress)
    for split in split_names:
        members = [(e, n) for e, n in recordings if e.split == split]
        folder = staging / split
        folder.mkdir()
        total = sum(n for _, n in members)
        out = {
            field: np.lib.format.open_memmap(
                folder / f"{field}.npy", "w+", np.float32, (total, dim)
            )
            for field, dim in dims.items()
        }
        rest, betas, rows, row = [], [], [], 0
        for entry, _ in members:
            recording = load_recording(entry, **load)
            frames = recording.num_frames
            if recording.motion.expressions.shape[1] != 100:
                raise ValueError(
                    f"{entry.npz}: expected 100 expression coefficients, got {recording.motion.expressions.shape[1]}"
                )
            motion = representation.from_axis_angle(
                torch.from_numpy(recording.motion.poses.reshape(frames, -1)).double(),
                torch.from_numpy(recording.motion.trans).double(),
            )
            out["motion"][row : row + frames] = motion.float().numpy()
            out["expressions"][row : row + frames] = recording.motion.expressions
            out["audio"][row : row + frames] = audio_encoder(recording.audio, frames)
            rest.append(rest_of(entry.speaker, entry))
            betas.append(_padded_betas(recording.motion.betas))
            rows.append(
                asdict(RecordingIndex(entry.id, entry.speaker, row, frames, str(entry.wav)))
            )
            row += frames
            bar.update(frames)
        for array in out.values():
            array.flush()
        np.save(folder / "rest_joints.npy", np.stack(rest).astype(np.float32))
        np.save(folder / "betas.npy", np.stack(betas))
        index[split] = rows
    bar.close()
    return index


def _padded_betas(betas: np.ndarray) -> np.ndarray:
    """One recording's betas as ``(300,)`` float32: zero-padded, or truncated past 300."""
    betas = np.asarray(betas, dtype=np.float32).reshape(-1)[:_NUM_BETAS]
    full = np.zeros(_NUM_BETAS, dtype=np.float32)
    full[: len(betas)] = betas
    return full


def _statistics(folder: Path) -> dict[str, np.ndarray]:
    """Per-channel mean and std (float64 accumulation, std floored at 1e-4 for constant channels)."""
    stats = {}
    for field in _FIELDS:
        data = np.load(folder / f"{field}.npy", mmap_mode="r")
        total = np.zeros(data.shape[1])
        total_sq = np.zeros(data.shape[1])
        for start in range(0, len(data), 65536):
            chunk = np.asarray(data[start : start + 65536], dtype=np.float64)
            total += chunk.sum(0)
            total_sq += (chunk * chunk).sum(0)
        mean = total / len(data)
        std = np.sqrt(np.maximum(total_sq / len(data) - mean * mean, 0.0))
        stats[f"{field}_mean"] = mean.astype(np.float32)
        stats[f"{field}_std"] = np.maximum(std, 1e-4).astype(np.float32)
    return stats


def _progress(total_frames: int, fps: float, enabled: bool):
    """A bar counting frames, shown in recording-minutes. Counting whole frames (not minutes,
    rounded) ends it exactly at its total: a total rounded down made tqdm warn "clamping frac"."""
    from tqdm.auto import tqdm

    return tqdm(
        total=total_frames, unit="min", unit_scale=1 / (fps * 60), desc="preprocessing",
        disable=not enabled,
        bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} recording-min [{elapsed}<{remaining}]",
    )  # fmt: skip
