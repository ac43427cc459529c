"""Skeleton and rotation maths: the one home of SMPL-X kinematics in GlobalDiff.

Pure torch, no I/O beyond reading rest-joint files, no Lightning. Everything that turns rotations
into positions, anchors or bone directions (losses, metrics, export, analysis) goes through here.
"""

from .rotations import (
    axis_angle_to_matrix,
    axis_angle_to_quaternion,
    geodesic_angle,
    matrix_to_axis_angle,
    matrix_to_quaternion,
    matrix_to_rot6d,
    orthonormalize,
    quaternion_to_axis_angle,
    quaternion_to_matrix,
    random_rotation_matrix,
    rot6d_to_matrix,
    rot6d_transpose,
)
from .skeleton import (
    SMPLX_FINGERTIPS,
    SMPLX_JOINT_GROUPS,
    SMPLX_JOINT_NAMES,
    SMPLX_MIRROR_JOINTS,
    SMPLX_NUM_JOINTS,
    SMPLX_PARENTS,
    Skeleton,
    angular_matrix,
    angular_matrix_difference,
    load_rest_joint_table,
    load_rest_joints,
    mirror_points,
    mirror_rotations,
)

__all__ = [
    "SMPLX_FINGERTIPS",
    "SMPLX_JOINT_GROUPS",
    "SMPLX_JOINT_NAMES",
    "SMPLX_MIRROR_JOINTS",
    "SMPLX_NUM_JOINTS",
    "SMPLX_PARENTS",
    "Skeleton",
    "angular_matrix",
    "angular_matrix_difference",
    "axis_angle_to_matrix",
    "axis_angle_to_quaternion",
    "geodesic_angle",
    "load_rest_joint_table",
    "load_rest_joints",
    "matrix_to_axis_angle",
    "matrix_to_quaternion",
    "matrix_to_rot6d",
    "mirror_points",
    "mirror_rotations",
    "orthonormalize",
    "quaternion_to_axis_angle",
    "quaternion_to_matrix",
    "random_rotation_matrix",
    "rot6d_to_matrix",
    "rot6d_transpose",
]
