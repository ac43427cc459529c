"""Speech file -> motion files: what ``globaldiff-generate`` does, callable from Python.

    from globaldiff.generation import SpeechToMotion
    generator = SpeechToMotion.from_checkpoint("checkpoints/last.ckpt")
    paths = generator.generate_file("speech.wav", speaker=2, out_dir="out")  # out/speech.npz, .mp4

A file is read in any common format, rate and channel count (:func:`globaldiff.data.load_audio`),
checked (long enough, not silent), turned into the audio features the model was trained with (the
encoder config is saved in the checkpoint), streamed window by window (8-frame seeds) and written
as a BEAT2 npz (``T = round(duration * fps)`` frames) plus a skeleton video with the speech muxed
in. Outputs of one file appear together or not at all.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .data.audio import SAMPLE_RATE, load_audio
from .utils.io import atomic_output

__all__ = [
    "AUDIO_SUFFIXES",
    "MIN_DURATION_S",
    "SILENCE_DBFS",
    "GeneratedMotion",
    "SpeechToMotion",
    "find_audio_files",
]

log = logging.getLogger(__name__)

AUDIO_SUFFIXES = (".wav", ".flac", ".mp3", ".ogg", ".oga", ".opus", ".m4a", ".aac", ".aiff", ".aif")
# Shorter audio cannot hold a gesture, and the audio encoders need more than a few frames.
MIN_DURATION_S = 1.0
# A file whose loudest sample stays below this level holds no speech to gesture to.
SILENCE_DBFS = -50.0


@dataclass(frozen=True)
class GeneratedMotion:
    """One generated clip: BEAT2 ``poses`` ``(T, 165)`` local axis-angle, ``trans`` ``(T, 3)``,
    ``expressions`` ``(T, 100)``, joint ``positions`` ``(T, 55, 3)`` and where it came from."""

    poses: np.ndarray
    trans: np.ndarray
    expressions: np.ndarray
    positions: np.ndarray
    fps: int
    speaker: int
    audio_path: Path
    duration_s: float
    betas: np.ndarray | None = None
    rest_joints: np.ndarray | None = None  # (55, 3) the body it is posed on (None: neutral)

    @property
    def num_frames(self) -> int:
        return len(self.poses)


def find_audio_files(path: str | Path) -> list[Path]:
    """``path`` itself if it is a file, else the audio files in the folder (sorted, not recursive)."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise FileNotFoundError(f"audio not found: {path} is neither a file nor a folder")
    files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in AUDIO_SUFFIXES)
    if not files:
        raise FileNotFoundError(
            f"no audio files in {path} (looked for {', '.join(AUDIO_SUFFIXES)})"
        )
    return files


class SpeechToMotion:
    """A trained generator with its audio encoder, ready to turn speech files into motion.

    Args:
        module: a trained :class:`~globaldiff.lightning.GlobalDiffModule`.
        audio_encoder: the feature encoder; default: the one saved in the checkpoint.
        steps / guidance_scale: solver steps and guidance (default: the checkpoint's own).
        precision: ``"32"``, ``"bf16"`` or ``"auto"`` (bf16 where the hardware has bf16 units; see
            ``GlobalDiffModule.sampling_network``).
    """

    def __init__(
        self,
        module,
        audio_encoder=None,
        steps: int | None = None,
        guidance_scale: float | None = None,
        precision: str = "32",
        device: str | torch.device = "cpu",
    ) -> None:
        self.module = module.to(device).eval()
        self.device = torch.device(device)
        if audio_encoder is None:
            audio_encoder = self._saved_audio_encoder()
        expected = module.network.config["audio_dim"]
        if audio_encoder.dim != expected:
            raise ValueError(
                f"the audio encoder gives {audio_encoder.dim} features per frame but the model was "
                f"trained on {expected}; use the encoder it was trained with"
            )
        self.audio_encoder = audio_encoder
        self.fps = round(float(getattr(audio_encoder, "fps", 30)))
        self.steps, self.guidance_scale, self.precision = steps, guidance_scale, precision

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        sampling: dict[str, Any] | None = None,
        official: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> SpeechToMotion:
        """``sampling``: other generation settings than the checkpoint's (filter, joins, solver;
        see ``GlobalDiffModule.load_for_sampling``); ``official``: where the released face model
        of a checkpoint of the official script lies (``repo``, ``face``)."""
        from .faults import CheckpointUnreadable
        from .lightning import GlobalDiffModule

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(
                f"generator checkpoint not found: {path} (ckpt_path=; a globaldiff-train "
                "task=generator run writes checkpoints/last.ckpt)"
            )
        try:
            module = GlobalDiffModule.load_for_sampling(
                path, sampling, official=official, map_location="cpu"
            )
        except CheckpointUnreadable as error:  # what is wrong with the file, in its words
            raise ValueError(
                f"cannot load {path} as a GlobalDiff generator: {error.reason}"
            ) from error
        except ValueError as error:
            if "unknown sampling settings" in str(error):
                raise
            raise ValueError(f"cannot load {path} as a GlobalDiff generator: {error}") from error
        except Exception as error:
            raise ValueError(f"cannot load {path} as a GlobalDiff generator: {error}") from error
        return cls(module, **kwargs)

    def _saved_audio_encoder(self):
        from hydra.utils import instantiate

        config = self.module.hparams.get("audio_config")
        if not config and self.module.hparams.get("official_checkpoint"):
            raise ValueError(
                f"{self.module.hparams.official_checkpoint} is a checkpoint of the official script, "
                "which records no audio encoder; it was trained on "
                f"{self.module.network.config['audio_dim']}-d features (WavLM-large for the "
                "released runs): set GLOBALDIFF_WAVLM_DIR=<local WavLM-large folder>, or give "
                "audio_encoder= (a conf/audio config)"
            )
        if not config:
            raise ValueError(
                "this checkpoint does not record its audio encoder (trained before it was saved); "
                "pass audio_encoder= (Python) or audio_encoder= config (globaldiff-generate)"
            )
        return instantiate(config)

    # ------------------------------------------------------------------ checks
    @property
    def speakers(self) -> list[int]:
        """The speaker ids the model was trained on (from the checkpoint)."""
        known = sorted(self.module.speaker_rest_joints)
        if known:
            return known
        return list(range(1, self.module.network.config["num_speakers"]))

    def check_speaker(self, speaker: int) -> int:
        if int(speaker) not in self.speakers:
            raise ValueError(
                f"unknown speaker {speaker}: this model was trained on speakers {self.speakers}"
            )
        return int(speaker)

    @staticmethod
    def load_speech(path: str | Path) -> np.ndarray:
        """A checked 16 kHz mono waveform: readable, at least one second long, not silent."""
        waveform = load_audio(path, SAMPLE_RATE)
        duration = len(waveform) / SAMPLE_RATE
        if duration < MIN_DURATION_S:
            raise ValueError(
                f"audio file {path} is {duration:.2f} s long; give at least {MIN_DURATION_S:g} s "
                "of speech"
            )
        peak = float(np.abs(waveform).max())
        level = 20.0 * np.log10(max(peak, 1e-12))
        if level < SILENCE_DBFS:
            raise ValueError(
                f"audio file {path} is silent (peak {level:.0f} dBFS, below {SILENCE_DBFS:g}); "
                "give a file with speech in it"
            )
        return waveform

    # ------------------------------------------------------------------ generation
    def seed_from_npz(self, path: str | Path) -> tuple[torch.Tensor, np.ndarray]:
        """The first 8 frames of a BEAT2 npz as a raw seed ``(1, 8, 333)``, and its betas."""
        from .data.beat2 import load_beat2_motion

        motion = load_beat2_motion(path, expected_fps=self.fps)
        frames = self.module.hparams.seed_frames
        if motion.num_frames < frames:
            raise ValueError(f"{path} has {motion.num_frames} frames; a seed needs {frames}")
        poses = torch.from_numpy(motion.poses[:frames].reshape(frames, -1))
        trans = torch.from_numpy(motion.trans[:frames])
        seed = self.module.representation.from_axis_angle(poses, trans)
        return seed[None].float(), motion.betas

    def __call__(
        self,
        audio_path: str | Path,
        speaker: int,
        seed: int = 0,
        seed_npz: str | Path | None = None,
        progress: bool = False,
    ) -> GeneratedMotion:
        """Generate motion for one speech file."""
        from .kinematics import Skeleton

        speaker = self.check_speaker(speaker)
        waveform = self.load_speech(audio_path)
        duration = len(waveform) / SAMPLE_RATE
        num_frames = max(1, round(duration * self.fps))
        features = self.audio_encoder(waveform, num_frames)
        seed_motion, betas = (None, None) if seed_npz is None else self.seed_from_npz(seed_npz)
        out = self.module.generate(
            torch.from_numpy(np.asarray(features, dtype=np.float32))[None].to(self.device),
            torch.tensor([speaker], device=self.device),
            seed_motion=None if seed_motion is None else seed_motion.to(self.device),
            seed=seed, steps=self.steps, guidance_scale=self.guidance_scale,
            precision=self.precision, progress=progress,
        )  # fmt: skip
        poses = out["poses"][0].float().cpu().numpy()
        trans = out["trans"][0].float().cpu().numpy()
        expressions = (
            out["expressions"][0].float().cpu().numpy()
            if "expressions" in out
            else np.zeros((num_frames, 100), dtype=np.float32)
        )
        # The speaker's own body when the checkpoint has it, else the neutral one.
        rest = self.module.speaker_rest_joints.get(speaker)
        skeleton = Skeleton.smplx(None if rest is None else torch.from_numpy(np.asarray(rest)))
        with torch.no_grad():
            positions = self.module.representation.positions(
                out["motion"][0].float().cpu(), skeleton
            ).numpy()
        return GeneratedMotion(
            poses=poses, trans=trans, expressions=expressions, positions=positions, fps=self.fps,
            speaker=speaker, audio_path=Path(audio_path), duration_s=duration, betas=betas,
            rest_joints=None if rest is None else np.asarray(rest, dtype=np.float32),
        )  # fmt: skip

    def write(
        self,
        result: GeneratedMotion,
        out_dir: str | Path,
        render: bool = True,
        gif: bool = False,
        progress: bool = False,
        formats: Sequence[str] = ("npz",),
    ) -> dict[str, Path]:
        """Write ``{stem}.npz`` and the other ``formats`` (``bvh``: :mod:`globaldiff.export`)
        (+ ``.mp4``, ``.gif``) in ``out_dir``; all appear together or none."""
        from .data.beat2 import save_beat2_motion
        from .export import FORMATS, ExportSettings, prepare_motion, write_bvh, write_glb
        from .visualization import render_video

        unknown = sorted(set(formats) - {"npz", *FORMATS})
        if unknown or not formats:
            raise ValueError(f"format must be among {['npz', *FORMATS]}, got {list(formats)}")
        out_dir = Path(out_dir)
        stem = result.audio_path.stem
        targets = {kind: out_dir / f"{stem}.{kind}" for kind in formats}
        if render:
            targets["video"] = out_dir / f"{stem}.mp4"
        if gif:
            targets["gif"] = out_dir / f"{stem}.gif"
        with contextlib.ExitStack() as stack:
            tmp = {key: stack.enter_context(atomic_output(path)) for key, path in targets.items()}
            if "npz" in tmp:
                save_beat2_motion(
                    tmp["npz"], result.poses, result.trans, result.expressions, result.betas,
                    fps=result.fps,
                )  # fmt: skip
            if {"bvh", "glb"} & set(tmp):
                from .kinematics import Skeleton

                rest = result.rest_joints
                rest = Skeleton.smplx().rest_joints.numpy() if rest is None else rest
                settings = ExportSettings()
                prepared = prepare_motion(
                    result.poses, result.trans, rest, result.fps, settings, result.expressions
                )
                if "bvh" in tmp:
                    write_bvh(tmp["bvh"], prepared, settings.units)
                if "glb" in tmp:
                    write_glb(tmp["glb"], prepared)
            if render or gif:
                render_video(
                    tmp.get("video"), {f"generated (speaker {result.speaker})": result.positions},
                    fps=result.fps, audio_path=result.audio_path, gif_path=tmp.get("gif"),
                    progress=progress,
                )  # fmt: skip
        return targets

    def generate_file(
        self,
        audio_path: str | Path,
        speaker: int,
        out_dir: str | Path,
        seed: int = 0,
        seed_npz: str | Path | None = None,
        render: bool = True,
        gif: bool = False,
        progress: bool = False,
        formats: Sequence[str] = ("npz",),
    ) -> dict[str, Path]:
        """Generate and write one file; returns the written paths by kind."""
        result = self(audio_path, speaker, seed=seed, seed_npz=seed_npz, progress=progress)
        return self.write(
            result, out_dir, render=render, gif=gif, progress=progress, formats=formats
        )

    def generate_files(
        self,
        audio_paths: Sequence[str | Path],
        speaker: int,
        out_dir: str | Path,
        skip_bad_files: bool = False,
        **kwargs: Any,
    ) -> tuple[list[dict[str, Path]], list[tuple[Path, str]]]:
        """Batch mode. Every file is checked before anything is generated, so a bad file stops the
        batch with nothing written, or is skipped (and reported) with ``skip_bad_files``.

        Returns the written paths per file and the ``(file, reason)`` of the skipped ones.
        """
        self.check_speaker(speaker)
        good, skipped = [], []
        for path in audio_paths:
            try:
                self.load_speech(path)
            except (FileNotFoundError, ValueError) as error:
                if not skip_bad_files:
                    raise
                log.warning("skipped %s: %s", path, error)
                skipped.append((Path(path), str(error)))
                continue
            good.append(Path(path))
        stems = [p.stem for p in good]
        clashes = sorted({s for s in stems if stems.count(s) > 1})
        if clashes:
            raise ValueError(
                f"several audio files share the names {clashes}; their outputs would overwrite "
                "each other: rename them or generate them into different out_dir"
            )
        return [self.generate_file(p, speaker, out_dir, **kwargs) for p in good], skipped
