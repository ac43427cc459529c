"""Checkpoints that are whole or absent, and that say so when they are not.

Writing: Lightning's ``TorchCheckpointIO`` writes a checkpoint straight onto its final path, so a
``kill -9`` (or a preemption) during the write leaves a truncated ``last.ckpt`` that the next
``ckpt_path=last`` cannot load. :class:`AtomicCheckpointIO` writes to a temporary file beside it and
renames it into place (an atomic replace on POSIX file systems), so ``last.ckpt`` always holds the
previous or the new checkpoint. Before it replaces ``last.ckpt`` it keeps the previous one as
``last-prev.ckpt`` (a hard link where the file system has them, so no moment passes without a
``last.ckpt``): the fallback of ``ckpt_path=last`` when ``last.ckpt`` itself is damaged, for one
checkpoint's worth of disk. A failed write (disk full, no permission, a read-only folder) removes
its temporary file and raises :class:`~globaldiff.faults.WriteFailed`, naming the file that is
intact. Temporary files orphaned by a killed writer are removed when the next run writes into the
same folder. ``conf/trainer/cpu.yaml`` (and so every trainer config) installs it.

Reading: :func:`check_checkpoint` opens a checkpoint without reading its tensors (``mmap``) and
turns every way it can be damaged into one :class:`~globaldiff.faults.CheckpointUnreadable` line;
every path that loads a checkpoint calls it first. :func:`newest_readable` is the fallback chain of
``ckpt_path=last``.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

from lightning.pytorch.plugins.io import TorchCheckpointIO

from ..faults import CheckpointUnreadable, WriteFailed
from .io import atomic_output

log = logging.getLogger(__name__)

__all__ = [
    "PREVIOUS_SUFFIX",
    "AtomicCheckpointIO",
    "check_checkpoint",
    "newest_readable",
    "nonfinite_tensors",
    "previous_path",
]

PREVIOUS_SUFFIX = "-prev"  # last.ckpt's previous save: last-prev.ckpt
_ZIP_MAGIC = b"PK\x03\x04"
_LFS_POINTER = b"version https://git-lfs"


def previous_path(path: str | Path) -> Path:
    """Where the previous save of ``path`` is kept: ``last.ckpt`` -> ``last-prev.ckpt``."""
    path = Path(path)
    return path.with_name(f"{path.stem}{PREVIOUS_SUFFIX}{path.suffix}")


def check_checkpoint(path: str | Path, setting: str = "ckpt_path") -> dict[str, Any]:
    """Open the checkpoint at ``path`` (tensors memory-mapped, not read) and return it; raise
    :class:`~globaldiff.faults.CheckpointUnreadable` naming the file, what is wrong with it and
    ``setting`` (the option that gave it) when it cannot be read."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path} ({setting}=)")
    size = path.stat().st_size
    with open(path, "rb") as handle:
        head = handle.read(64)
    fix = f"give another file as {setting}= (or delete it and train again)"
    if head.startswith(_LFS_POINTER):
        raise CheckpointUnreadable(
            path, "a Git LFS pointer, not the file (run `git lfs pull` where it came from)", fix
        )
    if not head.startswith(_ZIP_MAGIC):
        raise CheckpointUnreadable(
            path, f"not a PyTorch checkpoint ({size} bytes that are not a zip archive)", fix
        )
    import zipfile

    if not zipfile.is_zipfile(path):
        raise CheckpointUnreadable(
            path,
            f"truncated ({size} bytes; the end of its zip archive is missing: the write or copy "
            "was cut off)",
            fix,
        )
    try:
        state = torch.load(path, map_location="cpu", weights_only=False, mmap=True)
    except Exception as error:  # a damaged pickle or record inside a whole archive
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise CheckpointUnreadable(
            path, f"damaged ({type(error).__name__}: {reason})", fix
        ) from error
    if not isinstance(state, dict):
        raise CheckpointUnreadable(
            path, f"holds a {type(state).__name__}, not a checkpoint dict", fix
        )
    return state


def nonfinite_tensors(state_dict: dict[str, Any]) -> list[str]:
    """The names of the floating-point tensors of ``state_dict`` with a NaN or an infinity (one
    host sync for all of them)."""
    import torch

    names = [
        name
        for name, value in state_dict.items()
        if isinstance(value, torch.Tensor) and value.is_floating_point() and value.numel()
    ]
    if not names:
        return []
    finite = torch.stack([torch.isfinite(state_dict[n]).all() for n in names]).cpu()
    return [name for name, ok in zip(names, finite.tolist(), strict=True) if not ok]


def _step(state: dict[str, Any]) -> int:
    return int(state.get("global_step", -1))


def newest_readable(folder: str | Path, first: str = "last.ckpt") -> tuple[Path, int] | None:
    """The checkpoint ``ckpt_path=last`` resumes from in ``folder``, with its step: ``first``
    (``last.ckpt``) when it is readable, else the newest readable of its previous save
    (``last-prev.ckpt``) and the folder's other ``*.ckpt`` (the best one), by step; each one passed
    over is named in a warning. ``None`` when the folder holds no readable checkpoint."""
    folder = Path(folder)
    preferred = folder / first
    if preferred.is_file():
        try:
            return preferred, _step(check_checkpoint(preferred, "ckpt_path"))
        except CheckpointUnreadable as error:
            log.warning("%s", error)
    candidates = []
    for path in sorted(folder.glob("*.ckpt")):
        if path == preferred or path.name.startswith("."):
            continue
        try:
            candidates.append((_step(check_checkpoint(path, "ckpt_path")), path))
        except CheckpointUnreadable as error:
            log.warning("%s", error)
    if not candidates:
        return None
    step, path = max(candidates, key=lambda c: (c[0], c[1] == previous_path(preferred)))
    return path, step


class AtomicCheckpointIO(TorchCheckpointIO):
    """Atomic checkpoint writes that keep the previous ``last*.ckpt`` as ``last*-prev.ckpt``.

    ``keep_previous``: the file names whose previous save is kept (``last.ckpt`` by default; an
    empty list keeps none and saves that disk space).
    """

    def __init__(self, keep_previous: list[str] | tuple[str, ...] = ("last.ckpt",)) -> None:
        super().__init__()
        self.keep_previous = tuple(keep_previous)
        self._cleaned: set[Path] = set()

    def _clean_orphans(self, folder: Path) -> None:
        if folder in self._cleaned:
            return
        self._cleaned.add(folder)
        for orphan in folder.glob(".*.tmp.ckpt"):  # left by a writer killed mid-write
            log.info("removing the partial checkpoint %s of an interrupted run", orphan)
            orphan.unlink(missing_ok=True)

    def _keep_previous(self, path: Path, step: int) -> None:
        if path.name not in self.keep_previous or not path.is_file():
            return
        try:  # a damaged last.ckpt (the run resumed from its fallback) must not replace that one
            if _step(check_checkpoint(path)) == step:
                return  # the same step saved again (at its validation): keep the older one
        except CheckpointUnreadable:
            return
        previous = previous_path(path)
        staged = previous.with_name(f".{previous.stem}.{os.getpid()}.tmp{previous.suffix}")
        staged.unlink(missing_ok=True)
        try:
            os.link(path, staged)  # last.ckpt stays in place: a kill here loses nothing
        except OSError:  # no hard links on this file system: a copy
            import shutil

            shutil.copyfile(path, staged)
        os.replace(staged, previous)

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: str | Path, storage_options: Any | None = None
    ) -> None:
        path = Path(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._clean_orphans(path.parent)
            with atomic_output(path) as tmp:
                super().save_checkpoint(checkpoint, tmp, storage_options)
                self._keep_previous(path, int(checkpoint.get("global_step", -1)))
        except OSError as error:
            if path.is_file():
                kept = f"the previous {path.name} (step {_intact_step(path)}) is intact"
            elif previous_path(path).is_file():
                kept = f"{previous_path(path).name} is intact"
            else:
                kept = None
            raise WriteFailed("the checkpoint", path, error, kept) from error


def _intact_step(path: Path) -> str:
    try:
        return str(_step(check_checkpoint(path)))
    except (CheckpointUnreadable, OSError):
        return "?"
