"""Motion out of BEAT2 npz into the formats animation tools read: BVH and glTF 2.0 binary (.glb)
(Blender, MotionBuilder, Unity and Unreal through their importers).

A BVH file here is the SMPL-X joint tree with a speaker's rest offsets (``OFFSET`` = rest joint
minus its parent's; the root's zero), and per frame the root translation and
every joint's *local* rotation as Euler angles in degrees, in the order :data:`EULER_ORDER`
(``Zrotation Xrotation Yrotation``: ``R = Rz Rx Ry``). Read back by any BVH reader, its joints'
world positions are the project's forward kinematics (``Skeleton.positions_from_local``), since
both compute ``q_k = q_p(k) + G_p(k) (t_k - t_p(k))`` (tests/test_export.py checks it with
``bvhio`` to 1e-4 m).

A .glb file (:func:`glb_bytes`) holds one node per joint in the SMPL-X tree, each at its rest
offset from its parent, a skin over them (inverse bind matrices of the rest pose), and one
animation: every joint's local rotation as a quaternion channel and the root's translation,
linear interpolation at the motion's frame times. The 100 FLAME expression values per frame ride
along as a float accessor named in the animation's ``extras`` (``flame_expressions``). With a
local SMPL-X model (:class:`SmplxMesh`), the file also holds the body mesh for the recording's
betas, skinned to the joints (SMPL-X's linear blend skinning weights, the four largest per vertex),
with the 100 expression directions as morph targets whose weights the animation drives; the
skeleton is then the model's own joints for those betas. SMPL-X's pose-corrective blend shapes
have no glTF counterpart and are left out. glTF is in metres, ``y`` up, by its specification,
whatever the ``units`` setting.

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
    "SmplxMesh",
    "bvh_text",
    "glb_bytes",
    "posed_vertices",
    "prepare_motion",
    "write_bvh",
    "write_glb",
]

EULER_ORDER = "ZXY"  # the BVH channel order, intrinsic: R = Rz @ Rx @ Ry
ROOT_MODES = ("keep", "inplace", "ground")
UNITS = {"m": 1.0, "cm": 100.0}
FORMATS = ("bvh", "glb")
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
    expressions: np.ndarray | None = None  # (T, 100) FLAME coefficients, where the file has them


@dataclass
class SmplxMesh:
    """The SMPL-X body for one set of betas, what a .glb needs of it: rest ``vertices (V, 3)``,
    ``faces (F, 3)``, skinning ``weights (V, 55)``, the rest ``joints (55, 3)`` (the model's joint
    regressor on those vertices) and the expression directions ``(V, 3, E)``."""

    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    joints: np.ndarray
    expression_dirs: np.ndarray

    @classmethod
    def from_model(
        cls, model_path: str | Path, betas: np.ndarray | None = None, setting: str = "--smplx-model"
    ) -> SmplxMesh:
        """From a local SMPL-X npz (the file, or the folder holding ``smplx/SMPLX_NEUTRAL_2020.npz``),
        shaped by ``betas`` (zero-padded or cut to the model's shape components)."""
        from .metrics.face_vertices import smplx_model_file

        path = smplx_model_file(Path(model_path), "NEUTRAL_2020", setting)
        try:
            with np.load(path, allow_pickle=False) as data:
                model = {
                    k: data[k] for k in ("v_template", "f", "weights", "J_regressor", "shapedirs")
                }
        except (OSError, ValueError, KeyError) as error:
            raise ValueError(f"cannot read {path} as an SMPL-X model: {error}") from error
        shapedirs = model["shapedirs"].astype(np.float64)
        shape_dim = 300 if shapedirs.shape[2] >= 400 else 10  # SMPL-X 2020: 300 + 100
        coefficients = np.zeros(shape_dim)
        if betas is not None:
            betas = np.asarray(betas, dtype=np.float64).reshape(-1)[:shape_dim]
            coefficients[: len(betas)] = betas
        vertices = (
            model["v_template"].astype(np.float64) + shapedirs[..., :shape_dim] @ coefficients
        )
        regressor = model["J_regressor"]
        regressor = regressor.toarray() if hasattr(regressor, "toarray") else np.asarray(regressor)
        return cls(
            vertices=vertices, faces=model["f"].astype(np.uint32),
            weights=model["weights"].astype(np.float64), joints=regressor @ vertices,
            expression_dirs=shapedirs[..., shape_dim : shape_dim + 100],
        )  # fmt: skip


def posed_vertices(
    mesh: SmplxMesh, poses: np.ndarray, trans: np.ndarray, expressions: np.ndarray | None = None
) -> np.ndarray:
    """Linear blend skinning of ``mesh`` by BEAT2 ``poses (T, 165)`` and ``trans (T, 3)`` (and
    ``expressions (T, E)`` through its expression directions): vertices ``(T, V, 3)`` float32, as
    the .glb's skinned mesh moves (SMPL-X without its pose correctives)."""
    rotations = axis_angle_to_matrix(
        torch.from_numpy(np.asarray(poses, dtype=np.float64).reshape(len(poses), -1, 3))
    )
    skeleton = Skeleton.smplx(torch.from_numpy(mesh.joints))
    global_rotations, positions = skeleton.forward_kinematics(
        rotations, torch.from_numpy(np.asarray(trans, dtype=np.float64))
    )
    g, q = global_rotations.numpy(), positions.numpy()
    # v' = sum_j w_j (G_j (v - J_j) + q_j): blended rotations and offsets per vertex
    offsets = q - np.einsum("tjab,jb->tja", g, mesh.joints)
    rest = mesh.vertices
    out = np.empty((len(g), len(rest), 3), np.float32)
    for t in range(len(g)):
        vertices = rest
        if expressions is not None:
            count = mesh.expression_dirs.shape[2]
            vertices = rest + mesh.expression_dirs @ np.asarray(expressions[t][:count], np.float64)
        blended = (mesh.weights @ g[t].reshape(-1, 9)).reshape(-1, 3, 3)
        out[t] = np.einsum("vab,vb->va", blended, vertices) + mesh.weights @ offsets[t]
    return out


def prepare_motion(
    poses: np.ndarray,
    trans: np.ndarray,
    rest_joints: np.ndarray,
    fps: float,
    settings: ExportSettings,
    expressions: np.ndarray | None = None,
) -> PreparedMotion:
    """BEAT2 ``poses (T, 165)`` (local axis-angle), ``trans (T, 3)`` and ``expressions (T, 100)``
    at ``fps``, posed on ``rest_joints (55, 3)``, cut, resampled and placed as ``settings`` say."""
    from .data.beat2 import Beat2Motion, resample_motion

    poses = np.asarray(poses, dtype=np.float32).reshape(len(poses), -1, 3)
    trans = np.asarray(trans, dtype=np.float32)
    frames = slice(settings.start, settings.stop)
    poses, trans = poses[frames], trans[frames]
    if expressions is not None:
        expressions = np.asarray(expressions, dtype=np.float32)[frames]
    if len(poses) == 0:
        raise ValueError(
            f"the frame range {settings.start}:{settings.stop} selects no frames of the motion"
        )
    if settings.fps is not None and settings.fps != fps:
        motion = Beat2Motion(
            path=Path("motion.npz"), poses=poses, trans=trans,
            expressions=np.zeros((len(poses), 100), np.float32) if expressions is None else expressions,
            betas=np.zeros(10, np.float32), fps=fps, gender="neutral", model="smplx2020",
        )  # fmt: skip
        had_expressions = expressions is not None
        motion = resample_motion(motion, settings.fps)
        poses, trans, fps = motion.poses, motion.trans, settings.fps
        expressions = motion.expressions if had_expressions else None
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
    return PreparedMotion(rotations.astype(np.float64), trans, rest_joints, float(fps), expressions)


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


def _quaternions_xyzw(rotations: np.ndarray) -> np.ndarray:
    """``(T, J, 3, 3)`` -> glTF quaternions ``(T, J, 4)`` ``(x, y, z, w)``, each joint's sign kept
    continuous over time (a flip would make linear interpolation turn the long way round)."""
    from .kinematics import matrix_to_quaternion

    wxyz = matrix_to_quaternion(torch.from_numpy(rotations)).numpy()
    for t in range(1, len(wxyz)):
        flip = (wxyz[t] * wxyz[t - 1]).sum(-1) < 0
        wxyz[t, flip] *= -1
    return np.concatenate((wxyz[..., 1:], wxyz[..., :1]), axis=-1)


_ACCESSOR_TYPES = {1: "SCALAR", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
_COMPONENT_TYPES = {"<f4": 5126, "u1": 5121, "<u4": 5125}


class _GlbBuffer:
    """The binary chunk of a .glb and the JSON that describes it: accessors of float32 arrays."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(
        self, array: np.ndarray, width: int, bounds: bool = False, dtype: str = "<f4",
        target: int | None = None,
    ) -> int:  # fmt: skip
        array = np.ascontiguousarray(array, dtype=dtype).reshape(-1, width)
        view = {"buffer": 0, "byteOffset": len(self.data), "byteLength": array.nbytes}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.data += array.tobytes()
        self.data += b"\0" * (-len(self.data) % 4)
        accessor = {
            "bufferView": len(self.views) - 1, "componentType": _COMPONENT_TYPES[dtype],
            "count": len(array), "type": _ACCESSOR_TYPES[width],
        }  # fmt: skip
        if bounds:  # required for animation inputs and positions
            accessor["min"] = array.min(axis=0).tolist()
            accessor["max"] = array.max(axis=0).tolist()
        self.accessors.append(accessor)
        return len(self.accessors) - 1


def _mesh_node(buffer: _GlbBuffer, mesh: SmplxMesh) -> dict:
    """The skinned SMPL-X mesh with its expression morph targets: the glTF ``mesh`` object."""
    order = np.argsort(-mesh.weights, axis=1)[:, :4]
    weights = np.take_along_axis(mesh.weights, order, axis=1)
    weights = weights / weights.sum(axis=1, keepdims=True)
    order[weights == 0] = 0  # unused slots: joint 0 at weight 0
    attributes = {
        "POSITION": buffer.add(mesh.vertices, 3, bounds=True, target=34962),
        "JOINTS_0": buffer.add(order, 4, dtype="u1", target=34962),
        "WEIGHTS_0": buffer.add(weights, 4, target=34962),
    }
    count = mesh.expression_dirs.shape[2]
    targets = [
        {"POSITION": buffer.add(mesh.expression_dirs[..., k], 3, bounds=True, target=34962)}
        for k in range(count)
    ]
    indices = buffer.add(mesh.faces.reshape(-1), 1, dtype="<u4", target=34963)
    return {
        "name": "smplx",
        "primitives": [{"attributes": attributes, "indices": indices, "targets": targets}],
        "weights": [0.0] * count,
        "extras": {"targetNames": [f"expression_{k:03d}" for k in range(count)]},
    }


def glb_bytes(motion: PreparedMotion, name: str = "motion", mesh: SmplxMesh | None = None) -> bytes:
    """The glTF 2.0 binary of ``motion``: the joint node tree with a skin, one animation with a
    rotation channel per joint and the root's translation, expressions in ``extras``; with
    ``mesh`` (posed on the same rest joints), the skinned body whose expression morph targets
    the animation's ``weights`` channel drives."""
    import json
    import struct

    rest = motion.rest_joints.astype(np.float64)
    frames = len(motion.rotations)
    buffer = _GlbBuffer()
    nodes = []
    for joint, parent in enumerate(SMPLX_PARENTS):
        offset = rest[joint] - rest[parent] if parent >= 0 else rest[0]
        nodes.append({"name": SMPLX_JOINT_NAMES[joint], "translation": offset.tolist()})
    for joint, parent in enumerate(SMPLX_PARENTS[1:], start=1):
        nodes[parent].setdefault("children", []).append(joint)
    # The rest pose's world transform of each joint is a translation to its rest position.
    inverse_bind = np.tile(np.eye(4), (len(rest), 1, 1))
    inverse_bind[:, :3, 3] = -rest
    bind = buffer.add(inverse_bind.transpose(0, 2, 1), 16)  # glTF matrices are column-major
    times = buffer.add(np.arange(frames) / motion.fps, 1, bounds=True)
    samplers, channels = [], []
    quaternions = _quaternions_xyzw(motion.rotations)
    for joint in range(len(rest)):
        samplers.append({"input": times, "output": buffer.add(quaternions[:, joint], 4)})
        channels.append({"sampler": joint, "target": {"node": joint, "path": "rotation"}})
    samplers.append({"input": times, "output": buffer.add(motion.translation + rest[0], 3)})
    channels.append({"sampler": len(samplers) - 1, "target": {"node": 0, "path": "translation"}})
    animation: dict = {"name": name, "samplers": samplers, "channels": channels}
    expressions = motion.expressions
    if mesh is not None and expressions is None:
        expressions = np.zeros((frames, mesh.expression_dirs.shape[2]), np.float32)
    if expressions is not None:
        values = buffer.add(expressions.reshape(-1), 1)
        animation["extras"] = {
            "flame_expressions": {
                "accessor": values, "frames": frames, "coefficients": int(expressions.shape[1]),
                "fps": motion.fps, "layout": "row-major (frames, coefficients)",
            }
        }  # fmt: skip
    scene_nodes, meshes = [0], []
    if mesh is not None:
        if not np.allclose(mesh.joints, rest, atol=1e-5):
            raise ValueError("the mesh's joints are not the rest joints the motion is posed on")
        meshes.append(_mesh_node(buffer, mesh))
        nodes.append({"name": "body", "mesh": 0, "skin": 0})
        scene_nodes.append(len(nodes) - 1)
        samplers.append({"input": times, "output": values})
        channels.append(
            {"sampler": len(samplers) - 1, "target": {"node": len(nodes) - 1, "path": "weights"}}
        )
    document = {
        "asset": {"version": "2.0", "generator": "globaldiff-export"},
        "scene": 0,
        "scenes": [{"name": name, "nodes": scene_nodes}],
        "nodes": nodes,
        "skins": [
            {
                "name": "smplx",
                "joints": list(range(len(rest))),
                "skeleton": 0,
                "inverseBindMatrices": bind,
            }
        ],
        "animations": [animation],
        **({"meshes": meshes} if meshes else {}),
        "buffers": [{"byteLength": len(buffer.data)}],
        "bufferViews": buffer.views,
        "accessors": buffer.accessors,
    }
    text = json.dumps(document, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    binary = bytes(buffer.data)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return b"".join((
        struct.pack("<4sII", b"glTF", 2, total),
        struct.pack("<I4s", len(text), b"JSON"), text,
        struct.pack("<I4s", len(binary), b"BIN\0"), binary,
    ))  # fmt: skip


def write_glb(path: str | Path, motion: PreparedMotion, mesh: SmplxMesh | None = None) -> Path:
    """Write :func:`glb_bytes` to ``path`` atomically."""
    from .utils.io import atomic_output

    path = Path(path)
    with atomic_output(path) as tmp:
        tmp.write_bytes(glb_bytes(motion, path.stem, mesh))
    return path
