"""Data: the BEAT2 corpus, the synthetic corpus, audio features, the cache, windows, DataModule.

Data flows one way: files (:mod:`.beat2`, :mod:`.audio`) -> cached arrays (:mod:`.cache`) ->
windows (:mod:`.windows`) -> batches (:mod:`.datamodule`).
"""

from .audio import AudioEncoder, LibrosaFeatures, PretrainedSpeechFeatures, load_audio
from .beat2 import (
    BEAT2_POSE_SLICES,
    SPLIT_TYPES,
    Beat2Entry,
    Beat2Motion,
    Beat2Recording,
    check_recording,
    load_beat2_motion,
    load_recording,
    read_split_file,
    resample_motion,
    save_beat2_motion,
    select_recordings,
    speaker_from_id,
    validate_recordings,
)
from .cache import MotionCache, SplitArrays, build_cache
from .windows import MotionBatch, MotionWindows, window_starts

__all__ = [
    "BEAT2_POSE_SLICES",
    "SPLIT_TYPES",
    "AudioEncoder",
    "Beat2Entry",
    "Beat2Motion",
    "Beat2Recording",
    "LibrosaFeatures",
    "MotionBatch",
    "MotionCache",
    "MotionWindows",
    "PretrainedSpeechFeatures",
    "SplitArrays",
    "build_cache",
    "check_recording",
    "load_audio",
    "load_beat2_motion",
    "load_recording",
    "read_split_file",
    "resample_motion",
    "save_beat2_motion",
    "select_recordings",
    "speaker_from_id",
    "validate_recordings",
    "window_starts",
]
