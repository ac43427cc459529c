"""Speech loading and audio feature encoders aligned frame by frame to the motion.

Every encoder maps a 16 kHz mono waveform to ``(num_frames, dim)`` features, one row per motion
frame: row ``k`` summarises the audio of ``[k / fps, (k + 1) / fps)``. Encoders are chosen by config
(``conf/audio``) and know their own cache key, so changing one rebuilds the preprocessed cache.

- :class:`LibrosaFeatures` (default, offline): log-mel bands, onset strength, RMS energy and pitch.
- :class:`PretrainedSpeechFeatures`: WavLM / HuBERT hidden states through ``transformers`` from a
  local model folder (``pip install 'globaldiff[wavlm]'``); nothing is downloaded.

librosa is imported inside the functions that need it, through
:func:`~globaldiff.utils.librosa_import.import_librosa`: its first import compiles numba code (tens
of seconds in a fresh environment), which command-line ``--help`` should not pay, and processes
that compile it at the same time can corrupt its cache unless they take turns.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..utils.librosa_import import import_librosa

__all__ = [
    "AudioEncoder",
    "LibrosaFeatures",
    "PretrainedSpeechFeatures",
    "audio_duration",
    "load_audio",
    "pool_to_frames",
]

SAMPLE_RATE = 16_000


def audio_duration(path: str | Path) -> float:
    """Duration in seconds from the file header (no decoding), with a clear error for bad files."""
    import soundfile

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"audio file not found: {path}")
    try:
        info = soundfile.info(str(path))
    except Exception as error:
        raise ValueError(f"cannot read audio file {path}: {error}") from error
    return info.frames / info.samplerate


def load_audio(path: str | Path, sample_rate: int = SAMPLE_RATE) -> np.ndarray:
    """Any common audio file -> mono float32 ``(samples,)`` at ``sample_rate``.

    soundfile reads wav/flac/ogg/mp3 (libsndfile >= 1.1); other formats fall back to librosa's
    audioread path. Channels are averaged; other rates are resampled with soxr (librosa).
    """
    import soundfile

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"audio file not found: {path}")
    try:
        samples, rate = soundfile.read(str(path), dtype="float32", always_2d=True)
        samples = samples.mean(axis=1)
    except Exception as sf_error:
        try:  # formats libsndfile lacks (m4a, aac, ...) through audioread, if it has a backend
            import warnings

            librosa = import_librosa()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                samples, rate = librosa.load(str(path), sr=None, mono=True)
        except Exception:
            raise ValueError(f"cannot read audio file {path}: {sf_error}") from sf_error
    if samples.size == 0:
        raise ValueError(f"audio file {path} holds no samples")
    if not np.isfinite(samples).all():
        raise ValueError(f"audio file {path} contains NaN or infinite samples")
    if rate != sample_rate:
        librosa = import_librosa()
        samples = librosa.resample(samples, orig_sr=rate, target_sr=sample_rate, res_type="soxr_hq")
    return np.ascontiguousarray(samples, dtype=np.float32)


def pool_to_frames(
    features: np.ndarray, feature_rate: float, fps: float, num_frames: int, reduce: str = "mean"
) -> np.ndarray:
    """Pool feature rows at ``feature_rate`` Hz ``(N, D)`` into ``num_frames`` motion frames.

    Row ``j`` (time ``j / feature_rate``) goes to frame ``floor(j * fps / feature_rate)``; frames with
    no row (audio shorter than the motion) repeat the last one. ``reduce`` is ``"mean"`` or
    ``"max"`` (max keeps short onset peaks that a mean would blur). Returns ``(num_frames, D)``.
    """
    if features.ndim != 2 or len(features) == 0:
        raise ValueError(f"features must be a non-empty (N, D) array, got shape {features.shape}")
    frame_of_row = np.floor(np.arange(len(features)) * fps / feature_rate + 1e-9).astype(np.int64)
    keep = frame_of_row < num_frames
    frame_of_row, rows = frame_of_row[keep], features[keep]
    out = np.full((num_frames, features.shape[1]), -np.inf if reduce == "max" else 0.0)
    if reduce == "max":
        np.maximum.at(out, frame_of_row, rows)
    elif reduce == "mean":
        np.add.at(out, frame_of_row, rows)
        counts = np.bincount(frame_of_row, minlength=num_frames)[:, None]
        out = np.divide(out, counts, out=np.zeros_like(out), where=counts > 0)
    else:
        raise ValueError(f"reduce must be 'mean' or 'max', got {reduce!r}")
    filled = np.bincount(frame_of_row, minlength=num_frames) > 0
    last = np.maximum.accumulate(np.where(filled, np.arange(num_frames), 0))
    if not filled[0]:
        raise ValueError("the audio is shorter than one motion frame")
    return out[last].astype(np.float32)


@runtime_checkable
class AudioEncoder(Protocol):
    """What the data pipeline needs of an audio encoder."""

    sample_rate: int
    fps: float

    @property
    def dim(self) -> int: ...

    def cache_key(self) -> dict[str, Any]: ...

    def __call__(self, waveform: np.ndarray, num_frames: int) -> np.ndarray: ...


class LibrosaFeatures:
    """Log-mel + onset strength + log RMS + pitch at the motion frame rate (offline default).

    Analysis runs at ``hop_length`` samples (10 ms at 16 kHz), then each motion frame pools the
    analysis frames inside it: a mean for the spectral features, a max for the onset strength, so a
    syllable onset shows up in exactly one motion frame. Pitch is YIN's f0 as ``log2(f0 / 110)``,
    zeroed where the frame is near silent (YIN has no voicing decision). ``dim = n_mels + 3``.
    """

    def __init__(
        self,
        sample_rate: int = SAMPLE_RATE,
        fps: float = 30.0,
        n_mels: int = 64,
        n_fft: int = 1024,
        hop_length: int = 160,
        fmin: float = 60.0,
        fmax: float = 7600.0,
        f0_min: float = 65.0,
        f0_max: float = 500.0,
        silence_db: float = -50.0,
    ) -> None:
        self.sample_rate, self.fps = sample_rate, fps
        self.n_mels, self.n_fft, self.hop_length = n_mels, n_fft, hop_length
        self.fmin, self.fmax, self.f0_min, self.f0_max = fmin, fmax, f0_min, f0_max
        self.silence_db = silence_db

    @property
    def dim(self) -> int:
        return self.n_mels + 3

    def cache_key(self) -> dict[str, Any]:
        return {"encoder": "librosa", **{k: v for k, v in vars(self).items()}}

    def __call__(self, waveform: np.ndarray, num_frames: int) -> np.ndarray:
        """``(samples,)`` float32 at ``sample_rate`` -> ``(num_frames, dim)`` float32."""
        librosa = import_librosa()
        y = np.asarray(waveform, dtype=np.float32)
        if y.ndim != 1:
            raise ValueError(f"waveform must be mono (samples,), got shape {y.shape}")
        if len(y) < self.n_fft:
            raise ValueError(
                f"audio too short: {len(y) / self.sample_rate:.3f} s, need at least "
                f"{self.n_fft / self.sample_rate:.3f} s"
            )
        mel = librosa.feature.melspectrogram(
            y=y, sr=self.sample_rate, n_fft=self.n_fft, hop_length=self.hop_length,
            n_mels=self.n_mels, fmin=self.fmin, fmax=self.fmax,
        )  # fmt: skip
        log_mel = librosa.power_to_db(mel, ref=1.0, top_db=None).T / 10.0  # bels: O(1) values
        onset = librosa.onset.onset_strength(S=librosa.power_to_db(mel), sr=self.sample_rate)[
            :, None
        ]
        rms = librosa.feature.rms(y=y, frame_length=self.n_fft, hop_length=self.hop_length)[0]
        rms_db = librosa.amplitude_to_db(rms, ref=1.0, top_db=None)
        f0 = librosa.yin(
            y, fmin=self.f0_min, fmax=self.f0_max, sr=self.sample_rate,
            frame_length=self.n_fft, hop_length=self.hop_length,
        )  # fmt: skip
        pitch = np.where(rms_db > self.silence_db, np.log2(f0 / 110.0), 0.0)
        rows = min(len(log_mel), len(onset), len(rms_db), len(pitch))
        rate = self.sample_rate / self.hop_length
        dense = np.concatenate(
            (log_mel[:rows], rms_db[:rows, None] / 20.0, pitch[:rows, None]), axis=1
        )
        pooled = pool_to_frames(dense, rate, self.fps, num_frames, reduce="mean")
        onset_pooled = pool_to_frames(onset[:rows], rate, self.fps, num_frames, reduce="max")
        return np.concatenate(
            (pooled[:, : self.n_mels], onset_pooled, pooled[:, self.n_mels :]), axis=1
        )


class PretrainedSpeechFeatures:
    """Hidden states of a self-supervised speech model (WavLM, HuBERT) from a local folder.

    ``model_dir`` is a folder saved with ``save_pretrained`` (``config.json`` and weights); it is
    loaded with ``local_files_only=True``. ``layer`` picks a hidden state (default: the last).
    The model's 50 Hz frames are pooled into motion frames.
    """

    def __init__(
        self,
        model_dir: str | Path,
        layer: int | None = None,
        sample_rate: int = SAMPLE_RATE,
        fps: float = 30.0,
        device: str = "cpu",
    ) -> None:
        try:
            import transformers
        except ImportError as error:
            raise ImportError(
                "WavLM/HuBERT audio features need the optional 'transformers' package: "
                "pip install 'globaldiff[wavlm]'"
            ) from error
        model_dir = Path(model_dir)
        if not (model_dir / "config.json").is_file():
            raise FileNotFoundError(
                f"no speech model at {model_dir} (expected config.json and weights saved with "
                "save_pretrained); point audio.model_dir at a local WavLM/HuBERT folder"
            )
        import torch

        self.model = transformers.AutoModel.from_pretrained(str(model_dir), local_files_only=True)
        self.model.eval().to(device)
        self.model_dir, self.layer, self.device = model_dir, layer, device
        self.sample_rate, self.fps = sample_rate, fps
        self._torch = torch

    @property
    def dim(self) -> int:
        return int(self.model.config.hidden_size)

    def cache_key(self) -> dict[str, Any]:
        return {
            "encoder": "pretrained",
            "model_dir": str(self.model_dir.resolve()),
            "layer": self.layer,
            "fps": self.fps,
        }

    def __call__(self, waveform: np.ndarray, num_frames: int) -> np.ndarray:
        torch = self._torch
        y = torch.from_numpy(np.asarray(waveform, dtype=np.float32))[None].to(self.device)
        y = (y - y.mean()) / (y.std() + 1e-7)  # what the models' feature extractors do
        with torch.no_grad():
            out = self.model(y, output_hidden_states=True)
        states = out.hidden_states[self.layer if self.layer is not None else -1][0].cpu().numpy()
        rate = len(states) / (len(waveform) / self.sample_rate)
        return pool_to_frames(states, rate, self.fps, num_frames, reduce="mean")
