"""Reading the BEAT2 corpus in its own layout.

A corpus root (``.../beat_english_v2.0.0/``) holds ``smplxflame_30/{id}.npz`` (motion),
``wave16k/{id}.wav`` (speech), optional ``textgrid/{id}.TextGrid`` (word alignments) and
``train_test_split.csv`` (``id,type`` with type in train/val/test/additional). Ids are
``{speaker}_{name}_{type}_{start}_{end}``.

Each motion file holds ``poses`` (T, 165) local axis-angle of the 55 SMPL-X joints, ``trans``
(T, 3) metres with y up, ``expressions`` (T, 100) FLAME coefficients, ``betas`` (300,), ``model``,
``gender`` and ``mocap_frame_rate``. Every problem is reported with the file it came from.
"""

from __future__ import annotations

import csv
import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..kinematics import SMPLX_NUM_JOINTS
from .audio import SAMPLE_RATE, audio_duration, load_audio

__all__ = [
    "BEAT2_POSE_SLICES",
    "SPLIT_TYPES",
    "Beat2Entry",
    "Beat2Motion",
    "Beat2Recording",
    "check_recording",
    "load_beat2_motion",
    "load_recording",
    "read_split_file",
    "resample_motion",
    "save_beat2_motion",
    "select_recordings",
    "speaker_from_id",
    "validate_recordings",
]

log = logging.getLogger(__name__)

SPLIT_TYPES = ("train", "val", "test", "additional")
MOTION_DIR, AUDIO_DIR, TEXTGRID_DIR, SPLIT_FILE = (
    "smplxflame_30",
    "wave16k",
    "textgrid",
    "train_test_split.csv",
)

# Where each SMPL-X parameter lives in BEAT2's 165-wide pose vector.
BEAT2_POSE_SLICES: dict[str, slice] = {
    "global_orient": slice(0, 3),
    "body_pose": slice(3, 66),
    "jaw_pose": slice(66, 69),
    "leye_pose": slice(69, 72),
    "reye_pose": slice(72, 75),
    "left_hand_pose": slice(75, 120),
    "right_hand_pose": slice(120, 165),
}

_REQUIRED_KEYS = ("poses", "trans", "expressions", "betas", "mocap_frame_rate")


@dataclass(frozen=True)
class Beat2Motion:
    """One BEAT2 recording's motion, float32 arrays."""

    path: Path
    poses: np.ndarray  # (T, 55, 3) local axis-angle
    trans: np.ndarray  # (T, 3)
    expressions: np.ndarray  # (T, 100)
    betas: np.ndarray  # (num_betas,)
    fps: float
    gender: str
    model: str

    @property
    def num_frames(self) -> int:
        return self.poses.shape[0]


def speaker_from_id(recording_id: str) -> int:
    """BEAT2 ids are ``{speaker}_{name}_{type}_{start}_{end}``: ``'2_scott_0_1_1'`` -> 2."""
    head = Path(recording_id).stem.split("_")[0]
    if not head.isdigit():
        raise ValueError(
            f"{recording_id!r} is not a BEAT2 recording id ({{speaker}}_{{name}}_{{type}}_{{start}}_{{end}})"
        )
    return int(head)


def load_beat2_motion(path: str | Path, expected_fps: float | None = 30.0) -> Beat2Motion:
    """Read and check one BEAT2 motion npz; ``expected_fps=None`` accepts any frame rate.

    For a file at another rate, load it with ``expected_fps=None`` and :func:`resample_motion` it.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"BEAT2 motion file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            fields = {k: data[k] for k in data.files}
    except Exception as error:  # numpy, zipfile and OS errors of a damaged or foreign file
        raise ValueError(f"cannot read {path} as an npz file: {error}") from error
    missing = [k for k in _REQUIRED_KEYS if k not in fields]
    if missing:
        raise ValueError(
            f"{path}: missing keys {missing}; a BEAT2 smplxflame npz has {list(_REQUIRED_KEYS)}"
        )

    poses, trans = fields["poses"], fields["trans"]
    if poses.ndim != 2 or poses.shape[1] != SMPLX_NUM_JOINTS * 3:
        raise ValueError(f"{path}: 'poses' must have shape (T, 165), got {poses.shape}")
    num = poses.shape[0]
    if num == 0:
        raise ValueError(f"{path}: the recording has no frames")
    if trans.shape != (num, 3):
        raise ValueError(
            f"{path}: 'trans' must have shape ({num}, 3) like 'poses', got {trans.shape}"
        )
    expressions = fields["expressions"]
    if expressions.ndim != 2 or expressions.shape[0] != num:
        raise ValueError(
            f"{path}: 'expressions' must have {num} frames, got shape {expressions.shape}"
        )
    for key in ("poses", "trans", "expressions", "betas"):
        if not np.isfinite(fields[key]).all():
            raise ValueError(f"{path}: '{key}' contains NaN or infinite values")
    fps = float(fields["mocap_frame_rate"])
    if expected_fps is not None and abs(fps - expected_fps) > 1e-6:
        raise ValueError(
            f"{path}: mocap_frame_rate is {fps:g} fps, expected {expected_fps:g}; set "
            "data.resample_motion=true to resample it, or configure the frame rate"
        )
    return Beat2Motion(
        path=path,
        poses=poses.reshape(num, SMPLX_NUM_JOINTS, 3).astype(np.float32),
        trans=trans.astype(np.float32),
        expressions=expressions.astype(np.float32),
        betas=fields["betas"].astype(np.float32),
        fps=fps,
        gender=str(fields.get("gender", "neutral")),
        model=str(fields.get("model", "smplx2020")),
    )


def save_beat2_motion(
    path: str | Path,
    poses: np.ndarray,
    trans: np.ndarray,
    expressions: np.ndarray | None = None,
    betas: np.ndarray | None = None,
    fps: int = 30,
    gender: str = "neutral",
    model: str = "smplx2020",
) -> Path:
    """Write one motion as a BEAT2 ``smplxflame_30`` npz, atomically; returns ``path``.

    ``poses`` ``(T, 165)`` or ``(T, 55, 3)`` local axis-angle, ``trans`` ``(T, 3)``, ``expressions``
    ``(T, 100)`` (zeros when ``None``), ``betas`` (zeros, the neutral body, when ``None``; padded to
    300). Keys and dtypes are BEAT2's own, so its loaders and the SMPL-X tools read the file, and so
    does :func:`load_beat2_motion`.
    """
    from ..utils.io import atomic_output

    poses = np.asarray(poses, dtype=np.float32)
    num = poses.shape[0]
    poses = poses.reshape(num, -1)
    if poses.shape[1] != SMPLX_NUM_JOINTS * 3:
        raise ValueError(f"poses must be (T, 165) or (T, 55, 3), got {poses.shape}")
    trans = np.asarray(trans, dtype=np.float64)
    if trans.shape != (num, 3):
        raise ValueError(f"trans must be ({num}, 3) like poses, got {trans.shape}")
    expressions = (
        np.zeros((num, 100)) if expressions is None else np.asarray(expressions, dtype=np.float64)
    )
    if expressions.ndim != 2 or expressions.shape[0] != num:
        raise ValueError(f"expressions must be ({num}, 100), got {expressions.shape}")
    full_betas = np.zeros(300, dtype=np.float32)
    if betas is not None:
        betas = np.asarray(betas, dtype=np.float32).reshape(-1)[:300]
        full_betas[: len(betas)] = betas
    for key, value in (("poses", poses), ("trans", trans), ("expressions", expressions)):
        if not np.isfinite(value).all():
            raise ValueError(f"refusing to write {path}: '{key}' contains NaN or infinite values")
    with atomic_output(path) as tmp:
        np.savez(
            tmp,
            betas=full_betas,
            poses=poses,
            expressions=expressions,
            trans=trans,
            model=np.array(model),
            gender=np.array(gender),
            mocap_frame_rate=np.array(fps, dtype=np.int32),
        )
    return Path(path)


def resample_motion(motion: Beat2Motion, fps: float) -> Beat2Motion:
    """The same recording at ``fps``: rotations by normalised quaternion interpolation between the
    two nearest frames, translation and expressions linearly."""
    import torch

    from ..kinematics import axis_angle_to_quaternion, quaternion_to_axis_angle

    if abs(motion.fps - fps) < 1e-6:
        return motion
    duration = (motion.num_frames - 1) / motion.fps
    times = np.arange(int(np.floor(duration * fps + 1e-9)) + 1) / fps
    position = times * motion.fps
    lower = np.minimum(np.floor(position).astype(np.int64), motion.num_frames - 1)
    upper = np.minimum(lower + 1, motion.num_frames - 1)
    weight = (position - lower)[:, None]

    quat = axis_angle_to_quaternion(torch.from_numpy(motion.poses).double()).numpy()  # (T, 55, 4)
    q0, q1 = quat[lower], quat[upper]
    q1 = np.where((q0 * q1).sum(-1, keepdims=True) < 0, -q1, q1)  # shortest arc
    blended = (1 - weight[..., None]) * q0 + weight[..., None] * q1
    poses = quaternion_to_axis_angle(torch.from_numpy(blended)).numpy().astype(np.float32)

    def lerp(values: np.ndarray) -> np.ndarray:
        return ((1 - weight) * values[lower] + weight * values[upper]).astype(np.float32)

    return replace(
        motion,
        poses=poses,
        trans=lerp(motion.trans),
        expressions=lerp(motion.expressions),
        fps=float(fps),
    )


# ---------------------------------------------------------------------- the corpus
@dataclass(frozen=True)
class Beat2Entry:
    """One recording of a corpus: where its files are and which split it belongs to."""

    id: str
    speaker: int
    split: str  # the split it is used in (additional recordings used for training say "train")
    source_type: str  # the type in train_test_split.csv
    npz: Path
    wav: Path
    textgrid: Path | None


@dataclass(frozen=True)
class Beat2Recording:
    """A checked recording: motion and speech trimmed to the same duration."""

    entry: Beat2Entry
    motion: Beat2Motion
    audio: np.ndarray  # (samples,) float32 mono at sample_rate
    sample_rate: int

    @property
    def num_frames(self) -> int:
        return self.motion.num_frames


def _check_root(root: Path) -> None:
    if not root.is_dir():
        raise FileNotFoundError(f"BEAT2 root not found: {root}")
    missing = [name for name in (MOTION_DIR, AUDIO_DIR, SPLIT_FILE) if not (root / name).exists()]
    if missing:
        raise FileNotFoundError(
            f"{root} is not a BEAT2 corpus root: missing {missing} (expected the folder that holds "
            f"{MOTION_DIR}/, {AUDIO_DIR}/ and {SPLIT_FILE}, e.g. .../beat_english_v2.0.0)"
        )


def read_split_file(root: str | Path) -> list[tuple[str, str]]:
    """``(id, type)`` rows of ``train_test_split.csv``, checked: header, types, ids, duplicates."""
    root = Path(root)
    _check_root(root)
    path = root / SPLIT_FILE
    with path.open(newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None or [h.strip() for h in header[:2]] != ["id", "type"]:
            raise ValueError(f"{path}: the first line must be the header 'id,type', got {header}")
        rows, seen = [], set()
        for line, row in enumerate(reader, start=2):
            if not row or not "".join(row).strip():
                continue
            if len(row) < 2:
                raise ValueError(f"{path}:{line}: expected 'id,type', got {row}")
            recording_id, split = row[0].strip(), row[1].strip()
            if split not in SPLIT_TYPES:
                raise ValueError(
                    f"{path}:{line}: unknown split type {split!r} for {recording_id} (expected one of {list(SPLIT_TYPES)})"
                )
            speaker_from_id(recording_id)  # raises on malformed ids
            if recording_id in seen:
                raise ValueError(f"{path}:{line}: {recording_id} is listed twice")
            seen.add(recording_id)
            rows.append((recording_id, split))
    return rows


def select_recordings(
    root: str | Path,
    speakers: str | int | Iterable[int] = "all",
    splits: Sequence[str] = ("train", "val", "test"),
    use_additional: bool = False,
) -> list[Beat2Entry]:
    """The corpus entries for the chosen speakers and splits, in file order.

    ``speakers`` is ``"all"``, one id, or a list of ids. ``use_additional=True`` adds the recordings
    typed ``additional`` to the training split (BEAT2's extra training data), as EMAGE's
    ``additional_data`` does. An empty selection is an error that lists what the corpus holds.
    """
    root = Path(root)
    rows = read_split_file(root)
    for split in splits:
        if split not in ("train", "val", "test"):
            raise ValueError(f"unknown split {split!r}: choose from train, val, test")
    if speakers == "all":
        wanted = None
    elif isinstance(speakers, int):
        wanted = {speakers}
    else:
        wanted = {int(s) for s in speakers}
    entries = []
    for recording_id, source_type in rows:
        split = "train" if source_type == "additional" and use_additional else source_type
        speaker = speaker_from_id(recording_id)
        if split not in splits or (wanted is not None and speaker not in wanted):
            continue
        textgrid = root / TEXTGRID_DIR / f"{recording_id}.TextGrid"
        entries.append(
            Beat2Entry(
                id=recording_id,
                speaker=speaker,
                split=split,
                source_type=source_type,
                npz=root / MOTION_DIR / f"{recording_id}.npz",
                wav=root / AUDIO_DIR / f"{recording_id}.wav",
                textgrid=textgrid if textgrid.is_file() else None,
            )
        )
    if not entries:
        available = sorted({speaker_from_id(i) for i, _ in rows})
        types = sorted({t for _, t in rows})
        raise ValueError(
            f"no recordings in {root} for speakers={speakers!r}, splits={list(splits)}, "
            f"use_additional={use_additional}; the corpus has speakers {available} and types {types}"
        )
    return entries


def _aligned_frames(
    entry: Beat2Entry, motion_frames: int, audio_seconds: float, fps: float, tolerance_s: float
) -> int:
    motion_seconds = motion_frames / fps
    if abs(audio_seconds - motion_seconds) > tolerance_s:
        raise ValueError(
            f"{entry.wav}: audio lasts {audio_seconds:.2f} s but {entry.npz.name} has "
            f"{motion_seconds:.2f} s of motion (tolerance {tolerance_s:g} s, data.duration_tolerance_s)"
        )
    # A frame counts as covered when the audio reaches it to within a thousandth of a frame
    # (sample counts are rounded when a duration is written).
    return min(motion_frames, int(np.floor(audio_seconds * fps + 1e-3)))


def check_recording(
    entry: Beat2Entry, fps: float = 30.0, duration_tolerance_s: float = 1.0, resample: bool = False
) -> int:
    """Run every check on one recording without decoding its audio; returns its aligned frames."""
    motion = load_beat2_motion(entry.npz, expected_fps=None if resample else fps)
    frames = (
        motion.num_frames
        if not resample
        else int(np.floor((motion.num_frames - 1) / motion.fps * fps)) + 1
    )
    return _aligned_frames(entry, frames, audio_duration(entry.wav), fps, duration_tolerance_s)


def load_recording(
    entry: Beat2Entry,
    fps: float = 30.0,
    sample_rate: int = SAMPLE_RATE,
    duration_tolerance_s: float = 1.0,
    resample: bool = False,
) -> Beat2Recording:
    """Load, check and align one recording: both streams trimmed to the shorter duration."""
    motion = load_beat2_motion(entry.npz, expected_fps=None if resample else fps)
    if resample:
        motion = resample_motion(motion, fps)
    audio = load_audio(entry.wav, sample_rate)
    frames = _aligned_frames(
        entry, motion.num_frames, len(audio) / sample_rate, fps, duration_tolerance_s
    )
    if frames < 1:
        raise ValueError(f"{entry.npz}: shorter than one frame once aligned with {entry.wav}")
    trimmed = replace(
        motion,
        poses=motion.poses[:frames],
        trans=motion.trans[:frames],
        expressions=motion.expressions[:frames],
    )
    samples = round(frames * sample_rate / fps)
    return Beat2Recording(
        entry=entry, motion=trimmed, audio=audio[:samples], sample_rate=sample_rate
    )


def validate_recordings(
    entries: Sequence[Beat2Entry],
    fps: float = 30.0,
    duration_tolerance_s: float = 1.0,
    resample: bool = False,
    skip_bad: bool = False,
) -> tuple[list[tuple[Beat2Entry, int]], list[tuple[Beat2Entry, str]]]:
    """Check every entry: ``(good [(entry, aligned frames)], bad [(entry, message)])``.

    The first bad file raises unless ``skip_bad``; skipped files are logged one per line and
    returned, so callers can report them (never silently dropped).
    """
    good, bad = [], []
    for entry in entries:
        try:
            good.append((entry, check_recording(entry, fps, duration_tolerance_s, resample)))
        except (OSError, ValueError) as error:
            if not skip_bad:
                raise
            log.warning("skipping %s: %s", entry.id, error)
            bad.append((entry, str(error)))
    if not good:
        raise ValueError(
            "every selected recording failed its checks: " + "; ".join(m for _, m in bad)
        )
    return good, bad
