"""``globaldiff-generate``: speech files -> BEAT2 motion npz + skeleton video.

    globaldiff-generate ckpt_path=C audio=speech.wav speaker=2 out_dir=D   # D/speech.npz, D/speech.mp4
    globaldiff-generate ckpt_path=C audio=folder/ speaker=2 out_dir=D render=false gif=true

``audio=`` is the speech file or folder; it is stored as the config key ``speech_path``, because
``audio`` is also the name of the encoder config group (whose choice, for generation, comes from
the checkpoint). :func:`generate` is the plain function behind the command.
"""

from __future__ import annotations

import logging
import sys
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from ..config import CONFIG_DIR
from ..utils.console import quiet_third_party

log = logging.getLogger(__name__)

__all__ = ["generate", "main"]


def generate(cfg: DictConfig) -> dict[str, Any]:
    """Generate for ``cfg.speech_path`` (a file or a folder); returns ``{"outputs", "skipped"}``."""
    from hydra.utils import instantiate

    from ..generation import SpeechToMotion, find_audio_files

    _check_required(cfg)
    if cfg.get("print_config"):
        print(OmegaConf.to_yaml(cfg))
    files = find_audio_files(cfg.speech_path)
    encoder = instantiate(cfg.audio_encoder) if cfg.get("audio_encoder") else None
    generator = SpeechToMotion.from_checkpoint(
        cfg.ckpt_path, sampling=dict(cfg.get("sampling") or {}), audio_encoder=encoder,
        official=dict(cfg.get("official") or {}),
        steps=cfg.steps, guidance_scale=cfg.guidance_scale, precision=str(cfg.precision),
        device=cfg.device,
    )  # fmt: skip
    outputs, skipped = generator.generate_files(
        files, int(cfg.speaker), cfg.out_dir, skip_bad_files=bool(cfg.skip_bad_files),
        seed=int(cfg.seed), seed_npz=cfg.seed_npz, render=bool(cfg.render), gif=bool(cfg.gif),
        progress=bool(cfg.progress), formats=_formats(cfg.get("format", "npz")),
    )  # fmt: skip
    for paths in outputs:
        log.info("wrote %s", ", ".join(str(p) for p in paths.values()))
    for path, reason in skipped:
        log.warning("skipped %s: %s", path, reason)
    return {"outputs": outputs, "skipped": skipped}


USAGE = "globaldiff-generate ckpt_path=<run>/checkpoints/last.ckpt audio=speech.wav speaker=2"
# The keys a user must give, and what each one is, by the name used on the command line.
_REQUIRED = (
    ("ckpt_path", "ckpt_path", "a generator checkpoint"),
    ("speech_path", "audio", "a speech file or folder"),
    ("speaker", "speaker", "a training speaker id"),
)


def _formats(value: Any) -> list[str]:
    """``format=npz``, ``format=[npz,bvh]`` or ``format=npz,bvh``: the formats to write."""
    if isinstance(value, str):
        return [part.strip() for part in value.split(",") if part.strip()]
    return [str(part) for part in value]


def _check_required(cfg: DictConfig) -> None:
    """One line naming the first missing key, with an example command (not an OmegaConf trace)."""
    for key, flag, what in _REQUIRED:
        if OmegaConf.is_missing(cfg, key) or cfg.get(key) in (None, ""):
            raise ValueError(f"missing {flag}= ({what}), e.g. {USAGE}")


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="generate")
def _hydra_main(cfg: DictConfig) -> None:
    quiet_third_party()
    try:
        generate(cfg)
    except (FileNotFoundError, ValueError) as error:
        log.error("%s", error)
        raise SystemExit(2) from error


def _speech_override(argument: str) -> str:
    """``audio=X`` (and ``+audio=X``) on this command line names the speech: ``speech_path=X``."""
    for prefix in ("audio=", "+audio="):
        if argument.startswith(prefix):
            return "speech_path=" + argument[len(prefix) :]
    return argument


def main() -> None:
    sys.argv = [sys.argv[0], *(_speech_override(a) for a in sys.argv[1:])]
    _hydra_main()


if __name__ == "__main__":
    main()
