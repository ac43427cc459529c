"""Motion out of BEAT2 npz into the formats animation tools read: BVH (Blender, MotionBuilder,
Unity and Unreal through their importers).

A BVH file here is the SMPL-X joint tree with a speaker's rest offsets (``OFFSET`` = rest joint
minus its parent's; the root's zero), and per frame the root translation and
every joint's *local* rotation as Euler angles in degrees, in the order :data:`EULER_ORDER`
(``Zrotation Xrotation Yrotation``: ``R = Rz Rx Ry``). Read back by any BVH reader, its joints'
world positions are the project's forward kinematics (``Skeleton.positions_from_local``), since
both compute ``q_k = q_p(k) + G_p(k) (t_k - t_p(k))`` (tests/test_export.py checks it with
``bvhio`` to 1e-4 m).

Options shared by every format (:class:`ExportSettings`): where the root goes (``keep``,
``inplace``: the horizontal root motion removed; ``ground``: the first frame's pelvis over the
origin and its lowest foot joint on ``y = 0``), a frame range, resampling to another frame rate,
and the unit (``m`` or ``cm``). Axes are SMPL-X's: ``y`` up, the body facing ``+z``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .kinematics import SMPLX_JOINT_NAMES, SMPLX_PARENTS, Skeleton, axis_angle_to_matrix

__all__ = [
    "EULER_ORDER",
    "FORMATS",
    "ROOT_MODES",
    "ExportSettings",
    "bvh_text",
    "prepare_motion",
    "write_bvh",
]

EULER_ORDER = "ZXY"  # the BVH channel order, intrinsic: R = Rz @ Rx @ Ry
ROOT_MODES = ("keep", "inplace", "ground")
UNITS = {"m": 1.0, "cm": 100.0}
FORMATS = ("bvh",)
_FOOT_JOINTS = (7, 8, 10, 11)  # ankles and feet: what stands on the floor


@dataclass(frozen=True)
class ExportSettings:
    """How motion is written: ``root`` (:data:`ROOT_MODES`), ``start`` / ``stop`` (a frame range
    of the input, Python slice semantics), ``fps`` (resample to it; ``None``: as recorded) and
    ``units`` (``m`` or ``cm``)."""

    root: str = "keep"
    start: int | None = None
    stop: int | None = None
    fps: float | None = None
    units: str = "cm"

    def __post_init__(self) -> None:
        if self.root not in ROOT_MODES:
            raise ValueError(f"root must be one of {ROOT_MODES}, got {self.root!r}")
        if self.units not in UNITS:
            raise ValueError(f"units must be one of {tuple(UNITS)}, got {self.units!r}")
        if self.fps is not None and not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")


@dataclass
class PreparedMotion:
    """Motion ready to write, in metres: local rotations ``(T, 55, 3, 3)``, root translation
    ``(T, 3)``, the rest joints ``(55, 3)`` it is posed on, and its frame rate."""

    rotations: np.ndarray
    translation: np.ndarray
    rest_joints: np.ndarray
    fps: float


def prepare_motion(
    poses: np.ndarray,
    trans: np.ndarray,
    rest_joints: np.ndarray,
    fps: float,
    settings: ExportSettings,
) -> PreparedMotion:
    """BEAT2 ``poses (T, 165)`` (local axis-angle) and ``trans (T, 3)`` at ``fps``, posed on
    ``rest_joints (55, 3)``, cut, resampled and placed as ``settings`` say."""
    from .data.beat2 import Beat2Motion, resample_motion

    poses = np.asarray(poses, dtype=np.float32).reshape(len(poses), -1, 3)
    trans = np.asarray(trans, dtype=np.float32)
    poses, trans = poses[settings.start : settings.stop], trans[settings.start : settings.stop]
    if len(poses) == 0:
        raise ValueError(
            f"the frame range {settings.start}:{settings.stop} selects no frames of the motion"
        )
    if settings.fps is not None and settings.fps != fps:
        motion = Beat2Motion(
            path=Path("motion.npz"), poses=poses, trans=trans,
            expressions=np.zeros((len(poses), 100), np.float32), betas=np.zeros(10, np.float32),
            fps=fps, gender="neutral", model="smplx2020",
        )  # fmt: skip
        motion = resample_motion(motion, settings.fps)
        poses, trans, fps = motion.poses, motion.trans, settings.fps
    rotations = axis_angle_to_matrix(torch.from_numpy(np.ascontiguousarray(poses))).numpy()
    rest_joints = np.asarray(rest_joints, dtype=np.float64)
    trans = trans.astype(np.float64)
    if settings.root == "inplace":
        trans = trans * np.array([0.0, 1.0, 0.0])
    elif settings.root == "ground":
        skeleton = Skeleton.smplx(torch.from_numpy(rest_joints))
        first = skeleton.positions_from_local(
            torch.from_numpy(rotations[:1]).double(), torch.from_numpy(trans[:1])
        )[0].numpy()
        shift = np.array([-first[0, 0], -first[list(_FOOT_JOINTS), 1].min(), -first[0, 2]])
        trans = trans + shift
    return PreparedMotion(rotations.astype(np.float64), trans, rest_joints, float(fps))


def _euler_degrees(rotations: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    flat = rotations.reshape(-1, 3, 3)
    angles = Rotation.from_matrix(flat).as_euler(EULER_ORDER, degrees=True)
    return angles.reshape(*rotations.shape[:-2], 3)


def bvh_text(motion: PreparedMotion, units: str = "cm") -> str:
    """The BVH file of ``motion``: the 55-joint SMPL-X hierarchy, each leaf closed by an
    ``End Site`` along its bone, and one line per frame (root position, then every joint's
    Euler angles in :data:`EULER_ORDER`)."""
    scale = UNITS[units]
    rest = motion.rest_joints * scale
    children: dict[int, list[int]] = {j: [] for j in range(len(SMPLX_PARENTS))}
    for joint, parent in enumerate(SMPLX_PARENTS[1:], start=1):
        children[parent].append(joint)
    channels = " ".join(f"{axis}rotation" for axis in EULER_ORDER)
    lines: list[str] = ["HIERARCHY"]
    order: list[int] = []

    def write(joint: int, depth: int) -> None:
        pad = "  " * depth
        parent = SMPLX_PARENTS[joint]
        # The root's OFFSET is zero and its channels hold its whole position: readers differ on
        # whether a root OFFSET adds to its position channels.
        offset = rest[joint] - rest[parent] if parent >= 0 else np.zeros(3)
        head = "ROOT" if parent < 0 else "JOINT"
        lines.append(f"{pad}{head} {SMPLX_JOINT_NAMES[joint]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {offset[0]:.6f} {offset[1]:.6f} {offset[2]:.6f}")
        if parent < 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {channels}")
        else:
            lines.append(f"{pad}  CHANNELS 3 {channels}")
        order.append(joint)
        for child in children[joint]:
            write(child, depth + 1)
        if not children[joint]:  # BVH closes a chain with an end site: a third of the last bone
            tip = (rest[joint] - rest[parent]) / 3.0 if parent >= 0 else np.zeros(3)
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {tip[0]:.6f} {tip[1]:.6f} {tip[2]:.6f}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    write(0, 0)
    angles = _euler_degrees(motion.rotations)[:, order]  # (T, 55, 3) in hierarchy order
    root = (motion.translation + motion.rest_joints[0]) * scale
    values = np.concatenate((root, angles.reshape(len(angles), -1)), axis=1)
    lines += ["MOTION", f"Frames: {len(values)}", f"Frame Time: {1.0 / motion.fps:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in values]
    return "\n".join(lines) + "\n"


def write_bvh(path: str | Path, motion: PreparedMotion, units: str = "cm") -> Path:
    """Write :func:`bvh_text` to ``path`` atomically (a temporary file renamed into place)."""
    from .utils.io import atomic_output

    path = Path(path)
    with atomic_output(path) as tmp:
        tmp.write_text(bvh_text(motion, units))
    return path
