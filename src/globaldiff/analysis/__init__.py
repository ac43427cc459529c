"""Analyses of the representation (no trained model needed), of trained models' error by tree
depth, and of the FGD ruler."""

from .error_accumulation import (
    ErrorAccumulation,
    builtin_motion,
    error_accumulation,
    plot_error_accumulation,
    run_error_accumulation,
)
from .model_error import (
    DepthProfile,
    depth_profiles,
    generated_joint_errors,
    plot_depth_profiles,
    write_depth_csv,
)

__all__ = [
    "DepthProfile",
    "ErrorAccumulation",
    "builtin_motion",
    "depth_profiles",
    "error_accumulation",
    "generated_joint_errors",
    "plot_depth_profiles",
    "plot_error_accumulation",
    "run_error_accumulation",
    "write_depth_csv",
]
