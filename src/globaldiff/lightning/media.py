"""Rendered clips during training: ground truth | generated, side by side with the speech.

Every ``every_n_epochs`` validation epochs, rank 0 generates the first ``seconds`` of a validation
recording from its audio and first true frames, and writes to ``<run_dir>/media/``:

- ``clip-epoch{E:03d}-step{S:06d}.mp4``: the skeleton video (speech muxed in), and
- ``clip-epoch{E:03d}-step{S:06d}-fingertip.png``: the paper's fingertip-trajectory figure.

Both are also logged to the trackers that take media: a wandb run gets the video and the figure,
TensorBoard the figure. The renderer is :mod:`globaldiff.visualization`.
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path

import lightning as L
import torch

log = logging.getLogger(__name__)

__all__ = ["MediaCallback", "render_comparison"]


@torch.no_grad()
def render_comparison(
    module: L.LightningModule,
    recording: dict,
    out_path: str | Path,
    seconds: float = 10.0,
    fps: int = 30,
) -> tuple[dict[str, Path], object]:
    """Generate the first ``seconds`` of ``recording`` (a ``Beat2DataModule.recordings`` item)
    from its audio and first true frames, and render ground truth | generated with its speech to
    ``out_path``; the fingertip figure goes beside it (``<stem>-fingertip.png``).

    Returns the written paths (``video``, ``figure``) and the matplotlib figure.
    """
    from ..kinematics import Skeleton
    from ..visualization import plot_fingertip_trajectories, render_video, write_speech_segment

    out_path = Path(out_path)
    frames = min(len(recording["motion"]), max(1, round(seconds * fps)))
    device = module.device
    seed_frames = module.hparams.seed_frames
    out = module.generate(
        recording["audio"][None, :frames].to(device),
        torch.tensor([recording["speaker"]], device=device),
        recording["motion"][None, :seed_frames].to(device),
    )
    skeleton = Skeleton.smplx(recording["rest_joints"].float())
    representation = module.representation
    truth = representation.positions(recording["motion"][:frames].float(), skeleton)
    generated = representation.positions(out["motion"][0].float().cpu(), skeleton)
    motions = {"ground truth": truth.numpy(), "generated": generated.numpy()}
    with tempfile.TemporaryDirectory() as scratch:
        speech = write_speech_segment(
            recording["wav"], Path(scratch) / "speech.wav", 0, frames, fps
        )
        paths = render_video(out_path, motions, fps, audio_path=speech)
    figure_path = out_path.with_name(f"{out_path.stem}-fingertip.png")
    figure = plot_fingertip_trajectories(motions, figure_path, frames=frames)
    paths["figure"] = figure_path
    return paths, figure


class MediaCallback(L.Callback):
    """Render one validation clip every ``every_n_epochs`` (see the module docstring).

    Args:
        every_n_epochs: how often (in validation epochs) to render.
        seconds: length of the clip (the recording's start).
        recording: index of the validation recording to render.
        on_train_end: also render once when training ends.
    """

    def __init__(
        self,
        every_n_epochs: int = 5,
        seconds: float = 10.0,
        recording: int = 0,
        on_train_end: bool = True,
    ) -> None:
        self.every_n_epochs, self.seconds, self.recording = every_n_epochs, seconds, recording
        self.render_at_end = on_train_end
        self.written: list[dict[str, Path]] = []

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or (trainer.current_epoch + 1) % self.every_n_epochs:
            return
        self.render(trainer, pl_module)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.render_at_end:
            self.render(trainer, pl_module)

    @torch.no_grad()
    def render(self, trainer: L.Trainer, pl_module: L.LightningModule) -> dict[str, Path] | None:
        """Render now (rank 0 only); returns the written paths."""
        if trainer.global_rank != 0 or not hasattr(pl_module, "generate"):
            return None
        recordings = trainer.datamodule.recordings("val")
        if not recordings:
            return None
        recording = recordings[self.recording % len(recordings)]
        tag = f"epoch{trainer.current_epoch:03d}-step{trainer.global_step:06d}"
        media = Path(trainer.default_root_dir) / "media"
        paths, figure = render_comparison(
            pl_module, recording, media / f"clip-{tag}.mp4", self.seconds
        )
        self._log(trainer, paths, figure, recording["id"])
        self.written.append(paths)
        return paths

    @staticmethod
    def _log(trainer: L.Trainer, paths: dict[str, Path], figure, caption: str) -> None:
        from lightning.pytorch.loggers import TensorBoardLogger, WandbLogger

        for logger in trainer.loggers:
            if isinstance(logger, WandbLogger):
                import wandb

                logger.experiment.log(
                    {
                        "media/clip": wandb.Video(str(paths["video"]), caption=caption),
                        "media/fingertip": wandb.Image(str(paths["figure"]), caption=caption),
                        "trainer/global_step": trainer.global_step,
                    }
                )
            elif isinstance(logger, TensorBoardLogger):
                logger.experiment.add_figure("media/fingertip", figure, trainer.global_step)
