"""Looking at motion: skeleton videos (ground truth | generated side by side, speech muxed in) and
the fingertip-trajectory figure of the paper. Used by ``globaldiff-generate``,
``globaldiff-render``, ``globaldiff-analyze fingertip-trajectory`` and the training media callback.
"""

from .render import (
    PerspectiveRenderer,
    SkeletonRenderer,
    load_motion_positions,
    motion_positions,
    render_video,
    write_gif,
    write_speech_segment,
    write_video,
)
from .trajectory import RIGHT_MIDDLE_FINGERTIP, mean_acceleration, plot_fingertip_trajectories

__all__ = [
    "RIGHT_MIDDLE_FINGERTIP",
    "PerspectiveRenderer",
    "SkeletonRenderer",
    "load_motion_positions",
    "mean_acceleration",
    "motion_positions",
    "plot_fingertip_trajectories",
    "render_video",
    "write_gif",
    "write_speech_segment",
    "write_video",
]
