"""The motion representation switch: 333-dim frames <-> rotations and positions.

A frame is 55 joint rotations in 6D (330 values, joint-major) followed by the root translation
(3 values): ``x in R^{T x 333}``. ``kind="global"`` stores each joint's rotation relative to the
world (the paper's representation), ``kind="local"`` relative to its parent (the usual SMPL-X one,
for the ablation). This object is the one place that knows which is which: data, losses, metrics
and export all go through it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch

from .kinematics import (
    SMPLX_MIRROR_JOINTS,
    SMPLX_NUM_JOINTS,
    Skeleton,
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_rot6d,
    rot6d_to_matrix,
)

__all__ = ["MOTION_DIM", "ROTATION_DIM", "MotionRepresentation"]

ROTATION_DIM = SMPLX_NUM_JOINTS * 6  # 330
MOTION_DIM = ROTATION_DIM + 3  # 333

# Only the topology matters for local <-> global; any rest joints would do.
_TREE = Skeleton.smplx()

# Mirroring R -> M R M (M = diag(-1, 1, 1)) flips the signs of 6D entries (first column, second
# column) as below, and the translation's x.
_MIRROR_ROT6D_SIGNS = (1.0, -1.0, -1.0, -1.0, 1.0, 1.0)
_MIRROR_TRANSLATION_SIGNS = (-1.0, 1.0, 1.0)


@dataclass(frozen=True)
class MotionRepresentation:
    """Encode and decode 333-dim motion frames in the global or the local rotation representation."""

    kind: Literal["global", "local"] = "global"

    def __post_init__(self) -> None:
        if self.kind not in ("global", "local"):
            raise ValueError(f"representation kind must be 'global' or 'local', got {self.kind!r}")

    @property
    def dim(self) -> int:
        return MOTION_DIM

    # ------------------------------------------------------------------ encode
    def from_local_rotations(
        self, rot_local: torch.Tensor, translation: torch.Tensor
    ) -> torch.Tensor:
        """Local rotations ``(..., 55, 3, 3)`` and translation ``(..., 3)`` -> frames ``(..., 333)``."""
        rot = _TREE.local_to_global(rot_local) if self.kind == "global" else rot_local
        return torch.cat((matrix_to_rot6d(rot).flatten(-2), translation.to(rot.dtype)), dim=-1)

    def from_axis_angle(self, poses: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
        """BEAT2 poses ``(..., 165)`` local axis-angle and translation ``(..., 3)`` -> ``(..., 333)``."""
        rot_local = axis_angle_to_matrix(poses.unflatten(-1, (SMPLX_NUM_JOINTS, 3)))
        return self.from_local_rotations(rot_local, translation)

    # ------------------------------------------------------------------ decode
    def _check(self, frames: torch.Tensor) -> None:
        if frames.shape[-1] != MOTION_DIM:
            raise ValueError(
                f"motion frames must have {MOTION_DIM} values, got shape {tuple(frames.shape)}"
            )

    def split(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Frames ``(..., 333)`` -> 6D rotations ``(..., 55, 6)`` and translation ``(..., 3)``."""
        self._check(frames)
        return frames[..., :ROTATION_DIM].unflatten(-1, (SMPLX_NUM_JOINTS, 6)), frames[
            ..., ROTATION_DIM:
        ]

    def rotations(self, frames: torch.Tensor) -> torch.Tensor:
        """Rotation matrices ``(..., 55, 3, 3)`` in this representation's own kind (Gram-Schmidt)."""
        return rot6d_to_matrix(self.split(frames)[0])

    def global_rotations(self, frames: torch.Tensor) -> torch.Tensor:
        rot = self.rotations(frames)
        return rot if self.kind == "global" else _TREE.local_to_global(rot)

    def local_rotations(self, frames: torch.Tensor) -> torch.Tensor:
        rot = self.rotations(frames)
        return rot if self.kind == "local" else _TREE.global_to_local(rot)

    def local_rot6d(self, frames: torch.Tensor) -> torch.Tensor:
        """Local rotations in 6D ``(..., 330)``: the representation-independent input of the FGD evaluator."""
        return matrix_to_rot6d(self.local_rotations(frames)).flatten(-2)

    def to_axis_angle(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Frames ``(..., 333)`` -> BEAT2 poses ``(..., 165)`` (local axis-angle) and translation."""
        poses = matrix_to_axis_angle(self.local_rotations(frames)).flatten(-2)
        return poses, self.split(frames)[1]

    def positions(self, frames: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
        """Joint positions ``(..., 55, 3)``: the additive form for global frames, chained FK for local."""
        rot = self.rotations(frames)
        translation = self.split(frames)[1]
        if self.kind == "global":
            return skeleton.positions_from_global(rot, translation)
        return skeleton.positions_from_local(rot, translation)

    def body_positions(self, frames: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
        """Body-relative joint positions ``(..., 55, 3)``: the root rotation set to identity and the
        translation to zero, everything else as in the frames.

        This is how the BEAT2 evaluation (PantoMatrix ``emage_evaltools``) places the body for
        BeatAlign and L1 diversity: SMPL-X with ``global_orient = 0`` and ``transl = 0``, so the
        pelvis stays at ``rest_joints[0]`` and a turning or walking speaker does not move the
        joints. Chained FK over the local rotations, as SMPL-X does, for both kinds.
        """
        rot = self.local_rotations(frames).clone()
        rot[..., 0, :, :] = torch.eye(3, dtype=rot.dtype, device=rot.device)
        translation = rot.new_zeros(*rot.shape[:-3], 3)
        return skeleton.positions_from_local(rot, translation)

    # ------------------------------------------------------------------ augmentation
    def mirror(self, frames: torch.Tensor) -> torch.Tensor:
        """Left/right mirrored frames ``(..., 333)`` (a new tensor; the input is never modified).

        Exact for both kinds: joints swap sides and every rotation ``R`` becomes ``M R M``, which in
        6D is a sign pattern; the translation's x flips. Pair it with ``Skeleton.mirrored()``.
        """
        rot6d, translation = self.split(frames)
        rot_signs = rot6d.new_tensor(_MIRROR_ROT6D_SIGNS)
        mirrored = rot6d[..., list(SMPLX_MIRROR_JOINTS), :] * rot_signs
        return torch.cat(
            (mirrored.flatten(-2), translation * translation.new_tensor(_MIRROR_TRANSLATION_SIGNS)),
            dim=-1,
        )
