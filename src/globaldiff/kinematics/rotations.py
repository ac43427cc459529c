"""Rotation conversions: axis-angle <-> rotation matrix <-> 6D, and quaternions in between.

Every function is batched over arbitrary leading dimensions ``...``, differentiable, and safe at
the two places where the textbook formulas break: near the zero rotation (division by the angle)
and near a half turn (the axis is only defined up to sign, and ``acos`` of the trace loses all
precision). Conventions:

- rotation matrices act on column vectors, ``x' = R @ x``;
- quaternions are ``(w, x, y, z)``, scalar first;
- the 6D form is the first two *columns* of the matrix, ``(R[:, 0], R[:, 1])`` concatenated
  (Zhou et al., CVPR 2019), mapped back with Gram-Schmidt. (The official GlobalDiff scripts and
  pytorch3d take the first two rows, i.e. the 6D form of ``R^T``.)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = [
    "axis_angle_to_matrix",
    "axis_angle_to_quaternion",
    "geodesic_angle",
    "matrix_to_axis_angle",
    "matrix_to_quaternion",
    "matrix_to_rot6d",
    "orthonormalize",
    "quaternion_to_axis_angle",
    "quaternion_to_matrix",
    "random_rotation_matrix",
    "rot6d_to_matrix",
    "rot6d_transpose",
]

# Below this squared angle (rad^2) the closed forms are replaced by their Taylor series. The first
# omitted term is ~theta^6 / 5040 ~ 2e-16 relative at the threshold, exact to float64 precision.
_SMALL_ANGLE_SQ = 1e-4


def _check_last_dims(tensor: torch.Tensor, shape: tuple[int, ...], name: str) -> None:
    if tuple(tensor.shape[len(tensor.shape) - len(shape) :]) != shape:
        trailing = "x".join(str(s) for s in shape)
        raise ValueError(f"{name} must have shape (..., {trailing}), got {tuple(tensor.shape)}")


def _skew(v: torch.Tensor) -> torch.Tensor:
    """Cross-product matrices ``[v]_x`` of vectors ``(..., 3)`` -> ``(..., 3, 3)``."""
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack((zero, -z, y, z, zero, -x, -y, x, zero), dim=-1).unflatten(-1, (3, 3))


def axis_angle_to_matrix(axis_angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula, ``(..., 3)`` axis-angle (unit axis times angle in radians) -> ``(..., 3, 3)``."""
    _check_last_dims(axis_angle, (3,), "axis_angle")
    theta_sq = (axis_angle * axis_angle).sum(-1, keepdim=True)[..., None]  # (..., 1, 1)
    small = theta_sq < _SMALL_ANGLE_SQ
    # The unselected branch of torch.where still gets gradients: keep its input away from 0.
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta_sq), theta_sq))
    half = 0.5 * theta
    sin_over_theta = torch.where(
        small, 1 - theta_sq / 6 + theta_sq**2 / 120, torch.sin(theta) / theta
    )
    # (1 - cos t) / t^2 written as 2 sin^2(t/2) / t^2: no cancellation in float32.
    one_minus_cos_over_theta_sq = torch.where(
        small, 0.5 - theta_sq / 24 + theta_sq**2 / 720, 0.5 * (torch.sin(half) / half) ** 2
    )
    k = _skew(axis_angle)
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device)
    return eye + sin_over_theta * k + one_minus_cos_over_theta_sq * (k @ k)


def matrix_to_quaternion(matrix: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` -> unit quaternions ``(..., 4)`` with ``w >= 0``.

    Shepperd's method: of the four algebraically equivalent formulas, each row uses the one whose
    divisor (twice a quaternion component) is largest, so no case divides by a small number.
    """
    _check_last_dims(matrix, (3, 3), "matrix")
    m = matrix
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # 4 * component^2 for w, x, y, z; clamped because rounding can push them slightly negative.
    four_sq = torch.stack(
        (1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22), dim=-1
    )
    best = four_sq.argmax(dim=-1, keepdim=True)
    two_comp = torch.sqrt(four_sq.gather(-1, best).clamp_min(1e-12))  # 2 * |largest component|
    s = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    p = m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] + m[..., 1, 2]
    # Each candidate is (4 * q_i * q) for the component i in the first slot of that row.
    candidates = torch.stack(
        (
            torch.stack((four_sq[..., 0], s[0], s[1], s[2]), dim=-1),
            torch.stack((s[0], four_sq[..., 1], p[0], p[1]), dim=-1),
            torch.stack((s[1], p[0], four_sq[..., 2], p[2]), dim=-1),
            torch.stack((s[2], p[1], p[2], four_sq[..., 3]), dim=-1),
        ),
        dim=-2,
    )  # (..., 4, 4)
    index = best[..., None].expand(*best.shape[:-1], 1, 4)
    quat = candidates.gather(-2, index).squeeze(-2) / (2 * two_comp)
    quat = F.normalize(quat, dim=-1)
    return torch.where(quat[..., :1] < 0, -quat, quat)


def quaternion_to_matrix(quaternion: torch.Tensor) -> torch.Tensor:
    """Quaternions ``(..., 4)`` (any non-zero norm) -> rotation matrices ``(..., 3, 3)``."""
    _check_last_dims(quaternion, (4,), "quaternion")
    w, x, y, z = quaternion.unbind(-1)
    two_s = 2.0 / (quaternion * quaternion).sum(-1)
    return torch.stack(
        (
            1 - two_s * (y * y + z * z),
            two_s * (x * y - z * w),
            two_s * (x * z + y * w),
            two_s * (x * y + z * w),
            1 - two_s * (x * x + z * z),
            two_s * (y * z - x * w),
            two_s * (x * z - y * w),
            two_s * (y * z + x * w),
            1 - two_s * (x * x + y * y),
        ),
        dim=-1,
    ).unflatten(-1, (3, 3))


def quaternion_to_axis_angle(quaternion: torch.Tensor) -> torch.Tensor:
    """Quaternions ``(..., 4)`` -> axis-angle ``(..., 3)`` with angle in ``[0, pi]``.

    ``atan2`` of the vector and scalar parts is accurate at every angle, unlike ``acos(w)``.
    """
    _check_last_dims(quaternion, (4,), "quaternion")
    q = torch.where(quaternion[..., :1] < 0, -quaternion, quaternion)
    w, xyz = q[..., :1], q[..., 1:]
    n_sq = (xyz * xyz).sum(-1, keepdim=True)
    n = torch.sqrt(torch.where(n_sq > 0, n_sq, torch.ones_like(n_sq)))
    small = n_sq < _SMALL_ANGLE_SQ * w * w
    w_safe = torch.where(small, w, torch.ones_like(w))
    # angle / |xyz| = 2 atan2(n, w) / n, with its series 2/w (1 - n^2 / (3 w^2)) near n = 0.
    scale = torch.where(
        small, 2 / w_safe * (1 - n_sq / (3 * w_safe * w_safe)), 2 * torch.atan2(n, w) / n
    )
    return xyz * scale


def axis_angle_to_quaternion(axis_angle: torch.Tensor) -> torch.Tensor:
    """Axis-angle ``(..., 3)`` -> unit quaternions ``(..., 4)``."""
    _check_last_dims(axis_angle, (3,), "axis_angle")
    theta_sq = (axis_angle * axis_angle).sum(-1, keepdim=True)
    small = theta_sq < _SMALL_ANGLE_SQ
    theta = torch.sqrt(torch.where(small, torch.ones_like(theta_sq), theta_sq))
    sin_half_over_theta = torch.where(
        small, 0.5 - theta_sq / 48 + theta_sq**2 / 3840, torch.sin(0.5 * theta) / theta
    )
    cos_half = torch.where(small, 1 - theta_sq / 8 + theta_sq**2 / 384, torch.cos(0.5 * theta))
    return torch.cat((cos_half, axis_angle * sin_half_over_theta), dim=-1)


def matrix_to_axis_angle(matrix: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` -> axis-angle ``(..., 3)``, angle in ``[0, pi]``."""
    return quaternion_to_axis_angle(matrix_to_quaternion(matrix))


def matrix_to_rot6d(matrix: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` -> 6D ``(..., 6)``: first column, then second column."""
    _check_last_dims(matrix, (3, 3), "matrix")
    return torch.cat((matrix[..., :, 0], matrix[..., :, 1]), dim=-1)


def rot6d_to_matrix(rot6d: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """6D ``(..., 6)`` -> rotation matrices ``(..., 3, 3)`` by Gram-Schmidt.

    Any input whose two 3-vectors are neither (near) zero nor parallel maps to a proper rotation,
    so network outputs need no constraint. ``eps`` guards the normalisations against zeros.
    """
    _check_last_dims(rot6d, (6,), "rot6d")
    a1, a2 = rot6d[..., :3], rot6d[..., 3:]
    b1 = F.normalize(a1, dim=-1, eps=eps)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1, eps=eps)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-1)


def rot6d_transpose(rot6d: torch.Tensor) -> torch.Tensor:
    """6D ``(..., 6)`` of ``R`` -> 6D of ``R^T``: the columns' form to the rows' form (the official
    GlobalDiff scripts' and pytorch3d's) and back, an involution on rotations. Through
    Gram-Schmidt, so any 6D input (a network's output) maps to a rotation's."""
    return matrix_to_rot6d(rot6d_to_matrix(rot6d).transpose(-1, -2))


def orthonormalize(matrix: torch.Tensor) -> torch.Tensor:
    """Nearest-in-spirit rotation for slightly drifted matrices ``(..., 3, 3)`` (Gram-Schmidt on
    the first two columns; exact rotations are returned unchanged)."""
    return rot6d_to_matrix(matrix_to_rot6d(matrix))


def geodesic_angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle in radians ``(...,)`` of the rotation taking ``a`` to ``b``, both ``(..., 3, 3)``.

    ``atan2(|vee(M - M^T)| / 2, (trace(M) - 1) / 2)`` for ``M = a^T b``: accurate for tiny angles
    (where ``acos((trace - 1) / 2)`` is off by ~1e-4 rad in float32) and near pi, exactly 0 with a
    zero gradient at ``a = b``, and cheap enough for a training loss over every joint and frame.
    """
    # einsum rather than ``a.transpose(-1, -2) @ b``: the same values, and for millions of 3 x 3
    # products it does not depend on the inputs' layout (column-major rotations, as linalg.qr
    # returns them, make the batched matmul about 4x slower forward and backward on CPU).
    m = torch.einsum("...ki,...kj->...ij", a, b)
    cos = (m.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0
    skew = torch.stack(
        (m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]),
        dim=-1,
    )
    return torch.atan2(skew.norm(dim=-1) / 2.0, cos)


def random_rotation_matrix(
    *shape: int,
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Rotations ``(*shape, 3, 3)`` drawn uniformly from SO(3) (normalised Gaussian quaternions)."""
    q = torch.randn(*shape, 4, generator=generator, dtype=dtype, device=device)
    return quaternion_to_matrix(F.normalize(q, dim=-1))
