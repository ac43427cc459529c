"""Stand-ins for the authors' released files, in the release's layout and with seeded weights:
a clone of the official repository holding its two VAEs and its face model, and checkpoints as
its training script writes them (``torch.save(net.module.state_dict())`` to ``epoch_<N>``)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import torch

from globaldiff.models.official import (
    RELEASED_FILES,
    OfficialFaceModel,
    OfficialPartsNet,
    OfficialVAEEncoder,
)

LIBROSA_DIM = 67  # the quickstart's audio features (conf/audio/librosa.yaml)
SMALL_FACE = {"width": 32, "depth": 1, "heads": 2}


def _seeded(module: torch.nn.Module, seed: int) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    state = {}
    for name, value in module.state_dict().items():
        if value.dtype.is_floating_point:
            value = 0.05 * torch.randn(value.shape, generator=generator)
            if name.endswith("running_var"):
                value = value.abs() + 0.5
        state[name] = value
    return state


def write_official_clone(
    root: Path, audio_dim: int = LIBROSA_DIM, face: dict | None = None
) -> Path:
    """A folder laid out as a clone of the official repository, holding its three trained files."""
    for seed, (name, pools) in enumerate((("masked_vae2", 1), ("masked_vae3", 2))):
        path = root / RELEASED_FILES[name]
        path.parent.mkdir(parents=True, exist_ok=True)
        state = _seeded(OfficialVAEEncoder(pools=pools), seed)
        state["D.out_prj.weight"] = torch.zeros(333, 256)  # the decoder, which L_m does not use
        state["mask_val"] = torch.zeros(1, 1, 333)
        torch.save(state, path)
    face_file = root / RELEASED_FILES["face"]
    face_file.parent.mkdir(parents=True, exist_ok=True)
    model = OfficialFaceModel(audio_dim=audio_dim, **(SMALL_FACE if face is None else face))
    torch.save(_seeded(model, 2), face_file.parent / "best.pt")
    with zipfile.ZipFile(face_file, "w") as archive:  # as released: best.zip holding best.pt
        archive.write(face_file.parent / "best.pt", "best.pt")
    (face_file.parent / "best.pt").unlink()
    return root


def write_official_checkpoint(
    clone: Path, audio_dim: int = LIBROSA_DIM, width: int = 96, depth: int = 1, epoch: int = 19
) -> Path:
    """``Scripts/FM/ckpt/split/<run>/epoch_<N>`` as the official training script saves it, beside
    the clone's face model (``ckpt/split/SimpleSpeechModel``)."""
    path = (
        clone
        / "Scripts/FM/ckpt/split/DiffusionDITNetPartsFixedExpressions2PostNorm"
        / f"epoch_{epoch}"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    net = OfficialPartsNet(audio_dim=audio_dim, width=width, depth=depth)
    torch.save(_seeded(net, 7), path)
    return path
