"""The LightningDataModule: corpus -> checked recordings -> cache -> windows -> batches.

With ``root=None`` it uses the built-in synthetic corpus (written under ``cache_dir`` on first use,
in a folder named by the generator's version and the corpus arguments), so training runs offline
out of the box. Under DDP, Lightning calls ``prepare_data`` on one process per node (corpus
generation and preprocessing happen there once) and swaps the training sampler for a
``DistributedSampler``, so each process sees its own shard of the windows.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader

from ..kinematics import Skeleton, load_rest_joint_table, load_rest_joints
from ..representation import MotionRepresentation
from .audio import AudioEncoder, LibrosaFeatures
from .beat2 import select_recordings
from .cache import MotionCache, build_cache
from .windows import MotionWindows

__all__ = ["SYNTHETIC_REST_JOINTS", "Beat2DataModule"]

log = logging.getLogger(__name__)

# Where a corpus may keep its own per-speaker rest joints (the synthetic corpus does).
SYNTHETIC_REST_JOINTS = "rest_joint_position_by_speaker.npz"


class Beat2DataModule(L.LightningDataModule):
    """BEAT2-layout data for training (windows) and evaluation (windows and whole recordings).

    Args:
        root: BEAT2 corpus root (``.../beat_english_v2.0.0``); ``None`` = built-in synthetic corpus.
        cache_dir: where preprocessed caches (and the synthetic corpus) live.
        synthetic: ``{"speakers", "minutes", "eval_minutes", "seed"}`` of the synthetic corpus when
            ``root`` is None (see :func:`~globaldiff.data.synthetic.write_synthetic_beat2`);
            missing keys default to 4 speakers, 6 minutes, 4 eval minutes, seed 0.
        speakers: ``"all"``, one speaker id, or a list of ids.
        use_additional: add the recordings typed ``additional`` to training.
        representation: ``"global"`` or ``"local"`` rotations.
        audio: the audio feature encoder (default :class:`LibrosaFeatures`).
        rest_joints: per-speaker rest-joint file (``.mat``/``.npz``) or one ``.npy``; ``None`` uses
            the corpus' own ``rest_joint_position_by_speaker.npz`` if present, else the neutral body.
        window, stride, seed_frames: window length, hop and seed length in frames.
        eval_stride: hop of validation/test windows (default: ``window``, non-overlapping).
        mirror_prob: share of training windows mirrored left/right (0 for the generator, as in
            the official code; the VAE and evaluator tasks set 0.5 in ``task.data_overrides``).
        duration_tolerance_s: allowed audio/motion duration mismatch per recording.
        resample_motion: resample recordings whose frame rate is not ``fps`` instead of failing.
        skip_bad_files: skip (and report) recordings that fail their checks instead of failing.
    """

    def __init__(
        self,
        root: str | Path | None = None,
        cache_dir: str | Path = "data/cache",
        synthetic: dict[str, Any] | None = None,
        speakers: str | int | list[int] = "all",
        use_additional: bool = False,
        representation: str = "global",
        audio: AudioEncoder | None = None,
        rest_joints: str | Path | None = None,
        fps: float = 30.0,
        window: int = 60,
        stride: int = 20,
        seed_frames: int = 8,
        eval_stride: int | None = None,
        mirror_prob: float = 0.0,
        batch_size: int = 32,
        eval_batch_size: int | None = None,
        num_workers: int = 0,
        duration_tolerance_s: float = 1.0,
        resample_motion: bool = False,
        skip_bad_files: bool = False,
        progress: bool = True,
    ) -> None:
        super().__init__()
        self.root = Path(root) if root is not None else None
        self.cache_dir = Path(cache_dir)
        self.synthetic = {
            "speakers": 4, "minutes": 6.0, "eval_minutes": 4.0, "seed": 0, **(synthetic or {})
        }  # fmt: skip
        self.speakers, self.use_additional = speakers, use_additional
        self.representation = MotionRepresentation(representation)
        self.audio = audio if audio is not None else LibrosaFeatures(fps=fps)
        if abs(self.audio.fps - fps) > 1e-9:
            raise ValueError(
                f"the audio encoder runs at {self.audio.fps} fps but the data at {fps} fps"
            )
        self.rest_joints_path = Path(rest_joints) if rest_joints is not None else None
        self.fps, self.window, self.stride, self.seed_frames = fps, window, stride, seed_frames
        self.eval_stride = eval_stride or window
        self.mirror_prob = mirror_prob
        self.batch_size, self.eval_batch_size = batch_size, eval_batch_size or batch_size
        self.num_workers = num_workers
        self.duration_tolerance_s, self.resample_motion = duration_tolerance_s, resample_motion
        self.skip_bad_files, self.progress = skip_bad_files, progress
        self.cache: MotionCache | None = None
        self.datasets: dict[str, MotionWindows] = {}

    # ------------------------------------------------------------------ corpus and cache
    @property
    def corpus_root(self) -> Path:
        """``root``, or the synthetic corpus' folder under ``cache_dir/synthetic``.

        The folder name holds the generator's version
        (:data:`~globaldiff.data.synthetic.SYNTHETIC_CORPUS_VERSION`) and every argument of the
        corpus, e.g. ``v2_4spk_6min_eval4min_seed0`` (no ``eval`` part when ``eval_minutes`` is
        None), so a corpus written by another generator version or with other arguments is never
        reused.
        """
        if self.root is not None:
            return self.root
        from .synthetic import SYNTHETIC_CORPUS_VERSION

        s = self.synthetic
        eval_minutes = s.get("eval_minutes")
        evaluation = "" if eval_minutes is None else f"_eval{float(eval_minutes):g}min"
        name = (
            f"v{SYNTHETIC_CORPUS_VERSION}_{s['speakers']}spk_{float(s['minutes']):g}min"
            f"{evaluation}_seed{s['seed']}"
        )
        return self.cache_dir / "synthetic" / name

    def _ensure_corpus(self) -> Path:
        root = self.corpus_root
        if self.root is None and not (root / "train_test_split.csv").is_file():
            from .synthetic import write_synthetic_beat2

            log.info("writing the built-in synthetic corpus to %s", root)
            eval_minutes = self.synthetic.get("eval_minutes")
            try:
                write_synthetic_beat2(
                    root, speakers=int(self.synthetic["speakers"]),
                    minutes=float(self.synthetic["minutes"]), seed=int(self.synthetic["seed"]),
                    progress=self.progress,
                    eval_minutes=None if eval_minutes is None else float(eval_minutes),
                )  # fmt: skip
            except FileExistsError:
                # Another process (a second node's prepare_data on a shared file system) published
                # the same deterministic corpus first: use it.
                if not (root / "train_test_split.csv").is_file():
                    raise
                log.info("the synthetic corpus was written by another process meanwhile: %s", root)
        return root

    def _rest_joints(self, root: Path) -> tuple[dict[int, np.ndarray] | np.ndarray, str]:
        path = self.rest_joints_path
        if path is None and (root / SYNTHETIC_REST_JOINTS).is_file():
            path = root / SYNTHETIC_REST_JOINTS
        if path is None:
            log.warning(
                "no rest joints configured for %s: using the neutral SMPL-X body for every speaker",
                root,
            )
            return Skeleton.smplx().rest_joints.numpy(), "neutral"
        source = f"{path.resolve()}@{path.stat().st_mtime_ns}" if path.exists() else str(path)
        if path.suffix == ".npy":
            return load_rest_joints(path), source
        return load_rest_joint_table(path), source

    def _open_cache(self) -> MotionCache:
        root = self._ensure_corpus()
        entries = select_recordings(
            root, self.speakers, ("train", "val", "test"), self.use_additional
        )
        rest, source = self._rest_joints(root)
        return build_cache(
            self.cache_dir, entries, self.representation, self.audio, rest, fps=self.fps,
            duration_tolerance_s=self.duration_tolerance_s, resample=self.resample_motion,
            skip_bad=self.skip_bad_files, rest_joint_source=source, progress=self.progress,
        )  # fmt: skip

    def prepare_data(self) -> None:
        self._open_cache()

    def setup(self, stage: str | None = None) -> None:
        if self.cache is None:
            self.cache = self._open_cache()
            for skipped in self.cache.meta["skipped"]:
                log.warning("skipped %s: %s", skipped["id"], skipped["reason"])
        for split in self.cache.splits:
            if split not in self.datasets:
                train = split == "train"
                self.datasets[split] = MotionWindows(
                    self.cache.split(split), self.representation, self.window,
                    self.stride if train else self.eval_stride, self.seed_frames,
                    self.mirror_prob if train else 0.0,
                )  # fmt: skip

    # ------------------------------------------------------------------ loaders
    def _dataset(self, split: str) -> MotionWindows:
        if split not in self.datasets:
            held = list(self.datasets) or "nothing (call setup first)"
            raise RuntimeError(f"no {split} data: the selection holds {held}")
        return self.datasets[split]

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        dataset = self._dataset(split)
        batch_size = self.batch_size if split == "train" else self.eval_batch_size
        return DataLoader(
            dataset,
            batch_size=batch_size,
            shuffle=shuffle,
            drop_last=shuffle and len(dataset) >= batch_size,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    # ------------------------------------------------------------------ evaluation helpers
    def recordings(self, split: str) -> list[dict[str, Any]]:
        """Whole recordings of a split (see :meth:`SplitArrays.recording`), for sequence-level metrics."""
        arrays = self._dataset(split).arrays
        return [arrays.recording(i) for i in range(len(arrays.recordings))]

    def speaker_rest_joints(self, split: str = "train") -> dict[int, np.ndarray]:
        """Rest joints ``(55, 3)`` of every speaker in ``split``: which speakers a model trained on
        this data knows, and the body each one is rendered with."""
        arrays = self._dataset(split).arrays
        return {
            int(info.speaker): np.asarray(arrays.rest_joints[i], dtype=np.float32)
            for i, info in enumerate(arrays.recordings)
        }

    @property
    def stats(self) -> dict[str, torch.Tensor]:
        """Training-split mean/std per channel: ``motion_mean`` (333,), ``audio_std`` (F,), ..."""
        if self.cache is None:
            raise RuntimeError("call setup() before reading the normalisation statistics")
        return {k: torch.from_numpy(v) for k, v in self.cache.stats.items()}

    @property
    def audio_dim(self) -> int:
        return self.audio.dim
