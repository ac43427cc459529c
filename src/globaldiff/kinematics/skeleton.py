"""The SMPL-X skeleton: joint tree, rest joints, local <-> global rotations and joint positions.

Notation, for joint ``k`` with parent ``p(k)`` and rest joint positions ``t`` (``(55, 3)``, SMPL-X
template coordinates, metres):

- local rotation ``L_k`` (what SMPL-X / BEAT2 store), global rotation ``G_k = G_p(k) L_k``;
- bone offset ``b_k = t_k - t_p(k)``;
- posed joint ``q_k = q_p(k) + G_p(k) b_k`` with ``q_0 = t_0 + translation``: SMPL-X's own forward
  kinematics, so with a speaker's rest joints these are the joints SMPL-X returns.

Unrolling the recursion gives the paper's additive form, a *sum* of independently rotated bones
with no chained rotation products::

    q_k = q_0 + sum_{j in path(k), j != 0} G_p(j) b_j

``positions_from_global`` evaluates it as one contraction of all global rotations against a
precomputed (joint x parent-joint x 3) offset tensor, ``positions_from_local`` runs the usual
chained FK level by level (all joints of one tree depth at once).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ._neutral_rest_joints import SMPLX_NEUTRAL_REST_JOINTS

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
    "load_rest_joint_table",
    "load_rest_joints",
    "mirror_points",
    "mirror_rotations",
]

SMPLX_NUM_JOINTS = 55

# fmt: off
SMPLX_PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 15, 15, 15,
    20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38,
    21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53,
)
# fmt: on

_BODY_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "jaw", "left_eye", "right_eye",
)  # fmt: skip
_FINGERS = ("index", "middle", "pinky", "ring", "thumb")
SMPLX_JOINT_NAMES: tuple[str, ...] = _BODY_NAMES + tuple(
    f"{side}_{finger}{k}" for side in ("left", "right") for finger in _FINGERS for k in (1, 2, 3)
)

SMPLX_JOINT_GROUPS: dict[str, tuple[int, ...]] = {
    "hands": tuple(range(25, 55)),
    "left_hand": tuple(range(25, 40)),
    "right_hand": tuple(range(40, 55)),
    "upper_body": (3, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21),
    "lower_body": (0, 1, 2, 4, 5, 7, 8, 10, 11),
    "face": (22, 23, 24),
    # The body stream of the generator: everything but the fingers.
    "body": tuple(range(0, 25)),
}

# The distal finger joints, the leaves of the hand chains: SMPL-X has no fingertip joints, so the
# "fingertips" of the error analysis and of the paper's trajectory figure are these.
SMPLX_FINGERTIPS: tuple[int, ...] = tuple(25 + 3 * f + 2 for f in range(10))


# Left/right counterpart of every joint (self for the midline): the index map of mirroring.
SMPLX_MIRROR_JOINTS: tuple[int, ...] = tuple(
    SMPLX_JOINT_NAMES.index(
        name.replace("left_", "\0").replace("right_", "left_").replace("\0", "right_")
    )
    for name in SMPLX_JOINT_NAMES
)


def mirror_rotations(
    rot: torch.Tensor, mirror_joints: Sequence[int] = SMPLX_MIRROR_JOINTS
) -> torch.Tensor:
    """Reflect a pose through the body's sagittal plane (x -> -x in SMPL-X coordinates).

    ``(..., J, 3, 3)`` -> ``(..., J, 3, 3)``: joints swap sides and each rotation becomes
    ``M R M`` with ``M = diag(-1, 1, 1)``. Works for local and global rotations alike, because
    ``M M = I`` keeps chained products chained. Returns a new tensor.
    """
    flip = rot.new_tensor([-1.0, 1.0, 1.0])
    swapped = rot[..., list(mirror_joints), :, :]
    return swapped * flip[:, None] * flip[None, :]


def mirror_points(points: torch.Tensor) -> torch.Tensor:
    """Reflect points or translations ``(..., 3)`` through x = 0 (returns a new tensor)."""
    return points * points.new_tensor([-1.0, 1.0, 1.0])


@dataclass(frozen=True)
class _Topology:
    """Everything about a joint tree that does not depend on the rest joints (numpy, cached)."""

    parents: tuple[int, ...]
    depth: np.ndarray  # (J,) int, root = 0
    levels: tuple[np.ndarray, ...]  # joints of depth 1, 2, ... (root excluded)
    level_parent_slots: tuple[np.ndarray, ...]  # position of each parent inside the level above
    level_order: np.ndarray  # (J,) joints sorted by level, as the level tensors are concatenated
    child_towards: np.ndarray  # (J, J) int: child of i on the path to k, or 0
    strict_ancestor: np.ndarray  # (J, J) bool: i is a strict ancestor of k


@functools.lru_cache(maxsize=8)
def _topology(parents: tuple[int, ...]) -> _Topology:
    num = len(parents)
    depth = np.zeros(num, dtype=np.int64)
    for k in range(1, num):
        depth[k] = depth[parents[k]] + 1
    levels, slots = [], []
    previous = np.array([0])
    for d in range(1, int(depth.max()) + 1):
        joints = np.flatnonzero(depth == d)
        slot_of = {int(j): s for s, j in enumerate(previous)}
        slots.append(np.array([slot_of[parents[j]] for j in joints], dtype=np.int64))
        levels.append(joints)
        previous = joints
    child_towards = np.zeros((num, num), dtype=np.int64)
    strict_ancestor = np.zeros((num, num), dtype=bool)
    for k in range(num):
        j = k
        while j != 0:
            child_towards[k, parents[j]] = j
            strict_ancestor[k, parents[j]] = True
            j = parents[j]
    return _Topology(
        parents=parents,
        depth=depth,
        levels=tuple(levels),
        level_parent_slots=tuple(slots),
        level_order=np.concatenate([[0], *levels]),
        child_towards=child_towards,
        strict_ancestor=strict_ancestor,
    )


class Skeleton:
    """A joint tree with rest joints; converts rotations and computes joint positions.

    ``rest_joints`` is ``(J, 3)`` for one body, or batched ``(..., J, 3)``; batch dimensions
    broadcast against the leading dimensions of the rotations, e.g. ``(N, 1, J, 3)`` rest joints for
    ``(N, T, J, 3, 3)`` rotations of N windows of T frames from different speakers. The object is
    cheap to build (topology is cached per tree), so build one per batch.
    """

    def __init__(
        self,
        parents: Sequence[int],
        rest_joints: torch.Tensor | np.ndarray,
        names: Sequence[str] | None = None,
    ) -> None:
        parents = tuple(int(p) for p in parents)
        if (
            not parents
            or parents[0] != -1
            or any(not 0 <= p < k for k, p in enumerate(parents) if k)
        ):
            raise ValueError(
                "parents must start with -1 (the root) and list every other joint after its "
                f"parent (parents[k] < k); got {parents}"
            )
        rest = torch.as_tensor(rest_joints)
        if not rest.is_floating_point():
            rest = rest.to(torch.get_default_dtype())
        if rest.ndim < 2 or tuple(rest.shape[-2:]) != (len(parents), 3):
            raise ValueError(
                f"rest_joints must have shape (..., {len(parents)}, 3), got {tuple(rest.shape)}"
            )
        if not torch.isfinite(rest).all():
            raise ValueError("rest_joints contain NaN or infinite values")
        if names is not None and len(names) != len(parents):
            raise ValueError(f"{len(names)} names given for {len(parents)} joints")
        self._topology = _topology(parents)
        self.rest_joints = rest
        self.names = (
            tuple(names) if names is not None else tuple(f"joint_{k}" for k in range(len(parents)))
        )

    # ------------------------------------------------------------------ construction
    @classmethod
    def smplx(cls, rest_joints: torch.Tensor | np.ndarray | None = None) -> Skeleton:
        """The SMPL-X tree; ``rest_joints`` ``(..., 55, 3)`` or ``None`` for the built-in neutral body."""
        if rest_joints is None:
            rest_joints = torch.tensor(SMPLX_NEUTRAL_REST_JOINTS, dtype=torch.get_default_dtype())
        return cls(SMPLX_PARENTS, rest_joints, SMPLX_JOINT_NAMES)

    @classmethod
    def from_rest_joint_file(cls, path: str | Path, speaker: int | None = None) -> Skeleton:
        """SMPL-X tree with rest joints read by :func:`load_rest_joints`."""
        return cls.smplx(torch.from_numpy(load_rest_joints(path, speaker)))

    @classmethod
    def from_smplx_model(
        cls,
        model_path: str | Path,
        betas: torch.Tensor | np.ndarray | None = None,
        gender: str = "neutral",
    ) -> Skeleton:
        """Rest joints of the SMPL-X body model for shape ``betas`` ``(num_betas,)``.

        Needs the optional ``smplx`` package (``pip install 'globaldiff[smplx]'``) and the SMPL-X
        model files on disk (``model_path``: the folder holding ``smplx/SMPLX_NEUTRAL.npz`` or the
        file itself); nothing is downloaded.
        """
        try:
            import smplx
        except ImportError as error:
            raise ImportError(
                "Skeleton.from_smplx_model needs the optional 'smplx' package: "
                "pip install 'globaldiff[smplx]'"
            ) from error
        model_path = Path(model_path)
        if not model_path.exists():
            raise FileNotFoundError(
                f"SMPL-X model not found at {model_path}: download the SMPL-X model files "
                "(smplx.is.tue.mpg.de) and pass the folder that holds smplx/SMPLX_*.npz"
            )
        betas_t = torch.zeros(10) if betas is None else torch.as_tensor(betas, dtype=torch.float32)
        betas_t = betas_t.reshape(1, -1)
        model = smplx.create(
            str(model_path),
            model_type="smplx",
            gender=gender,
            num_betas=betas_t.shape[1],
            use_pca=False,
        )
        with torch.no_grad():
            joints = model(betas=betas_t, return_verts=False).joints[0, :SMPLX_NUM_JOINTS]
        return cls.smplx(joints)

    # ------------------------------------------------------------------ properties
    @property
    def parents(self) -> tuple[int, ...]:
        return self._topology.parents

    @property
    def num_joints(self) -> int:
        return len(self._topology.parents)

    @property
    def depth(self) -> tuple[int, ...]:
        """Number of bones between each joint and the root."""
        return tuple(int(d) for d in self._topology.depth)

    @property
    def bone_offsets(self) -> torch.Tensor:
        """``b_k = t_k - t_p(k)`` for joints 1..J-1, ``(..., J-1, 3)``."""
        parents = list(self.parents[1:])
        return self.rest_joints[..., 1:, :] - self.rest_joints[..., parents, :]

    def to(
        self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> Skeleton:
        """The same skeleton with its rest joints on ``device`` / in ``dtype``."""
        moved = Skeleton.__new__(Skeleton)
        moved._topology, moved.names = self._topology, self.names
        moved.rest_joints = self.rest_joints.to(device=device, dtype=dtype)
        return moved

    def mirrored(self, mirror_joints: Sequence[int] = SMPLX_MIRROR_JOINTS) -> Skeleton:
        """The reflected body: ``t'_k = M t_mirror(k)``, so that mirrored rotations on it give the
        mirrored positions ``M q_mirror(k)`` even for a slightly asymmetric speaker."""
        flipped = mirror_points(self.rest_joints[..., list(mirror_joints), :])
        return Skeleton(self.parents, flipped, self.names)

    def __repr__(self) -> str:
        return (
            f"Skeleton(num_joints={self.num_joints}, rest_joints={tuple(self.rest_joints.shape)})"
        )

    # ------------------------------------------------------------------ rotations
    def _check_rotations(self, rot: torch.Tensor, name: str) -> None:
        if rot.ndim < 3 or tuple(rot.shape[-3:]) != (self.num_joints, 3, 3):
            raise ValueError(
                f"{name} must have shape (..., {self.num_joints}, 3, 3), got {tuple(rot.shape)}"
            )

    def _rest_like(self, reference: torch.Tensor) -> torch.Tensor:
        return self.rest_joints.to(device=reference.device, dtype=reference.dtype)

    def _chain(
        self, rot_local: torch.Tensor, root_and_bones: tuple[torch.Tensor, torch.Tensor] | None
    ):
        """Level-by-level chained products; optionally carries positions along.

        Returns global rotations ``(..., J, 3, 3)`` and, when ``root_and_bones`` is given, positions
        ``(..., J, 3)``. Each tree level is one batched matmul, so the Python loop runs over the
        11 depths of SMPL-X, not its 55 joints.
        """
        top = self._topology
        rot_levels = [rot_local[..., :1, :, :]]
        pos_levels = None
        if root_and_bones is not None:
            root, bones = root_and_bones  # (..., 3), (..., J, 3) with bones[..., 0] unused
            pos_levels = [root[..., None, :]]
        for joints, slots in zip(top.levels, top.level_parent_slots, strict=True):
            parent_rot = rot_levels[-1][..., slots, :, :]
            rot_levels.append(parent_rot @ rot_local[..., joints, :, :])
            if pos_levels is not None:
                rotated = (parent_rot @ bones[..., joints, :, None]).squeeze(-1)
                pos_levels.append(pos_levels[-1][..., slots, :] + rotated)
        inverse = torch.from_numpy(np.argsort(top.level_order)).to(rot_local.device)
        rot_global = torch.cat(rot_levels, dim=-3).index_select(-3, inverse)
        if pos_levels is None:
            return rot_global, None
        return rot_global, torch.cat(pos_levels, dim=-2).index_select(-2, inverse)

    def local_to_global(self, rot_local: torch.Tensor) -> torch.Tensor:
        """``G_k = G_p(k) L_k``: ``(..., J, 3, 3)`` -> ``(..., J, 3, 3)``."""
        self._check_rotations(rot_local, "rot_local")
        return self._chain(rot_local, None)[0]

    def global_to_local(self, rot_global: torch.Tensor) -> torch.Tensor:
        """``L_k = G_p(k)^T G_k`` (fully parallel): ``(..., J, 3, 3)`` -> ``(..., J, 3, 3)``."""
        self._check_rotations(rot_global, "rot_global")
        parents = list(self.parents[1:])
        children = rot_global[..., parents, :, :].transpose(-1, -2) @ rot_global[..., 1:, :, :]
        return torch.cat((rot_global[..., :1, :, :], children), dim=-3)

    # ------------------------------------------------------------------ positions
    def _root_position(self, translation: torch.Tensor, rest: torch.Tensor) -> torch.Tensor:
        if translation.shape[-1:] != (3,):
            raise ValueError(
                f"translation must have shape (..., 3), got {tuple(translation.shape)}"
            )
        return rest[..., 0, :] + translation

    def forward_kinematics(
        self, rot_local: torch.Tensor, translation: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Chained FK: local rotations ``(..., J, 3, 3)``, translation ``(..., 3)`` ->
        (global rotations ``(..., J, 3, 3)``, positions ``(..., J, 3)``)."""
        self._check_rotations(rot_local, "rot_local")
        rest = self._rest_like(rot_local)
        bones = rest - rest[..., [0, *self.parents[1:]], :]
        return self._chain(rot_local, (self._root_position(translation, rest), bones))

    def positions_from_local(
        self, rot_local: torch.Tensor, translation: torch.Tensor
    ) -> torch.Tensor:
        """Joint positions ``(..., J, 3)`` by chained FK over local rotations ``(..., J, 3, 3)``."""
        return self.forward_kinematics(rot_local, translation)[1]

    def _path_offsets(self, rest: torch.Tensor) -> torch.Tensor:
        """``C[..., k, i, :] = t_c - t_i`` for the child ``c`` of ``i`` on the path to ``k`` (0 where
        ``i`` is not a strict ancestor of ``k``): ``(..., J, J, 3)``, so that
        ``q_k = q_0 + sum_i G_i C[k, i]`` folds bones and paths into one contraction."""
        top = self._topology
        child = torch.from_numpy(top.child_towards).to(rest.device)
        mask = torch.from_numpy(top.strict_ancestor).to(device=rest.device, dtype=rest.dtype)
        towards = rest[..., child.reshape(-1), :].unflatten(-2, child.shape)  # (..., J, J, 3)
        return (towards - rest[..., None, :, :]) * mask[..., None]

    def positions_from_global(
        self, rot_global: torch.Tensor, translation: torch.Tensor
    ) -> torch.Tensor:
        """Joint positions ``(..., J, 3)`` from global rotations ``(..., J, 3, 3)`` by the additive form.

        All frames that share rest joints go through one matrix product
        ``(frames * 3, J * 3) @ (J * 3, J)``; rest-joint batch dimensions become the batch of a
        ``bmm``, so per-speaker skeletons cost no more than a shared one.
        """
        self._check_rotations(rot_global, "rot_global")
        rest = self._rest_like(rot_global)
        num = self.num_joints
        root = self._root_position(translation, rest)
        rot_batch, rest_batch = rot_global.shape[:-3], rest.shape[:-2]
        batch = torch.broadcast_shapes(rot_batch, rest_batch)
        rot = rot_global.expand(*batch, num, 3, 3)
        rest_dims = (1,) * (len(batch) - len(rest_batch)) + tuple(rest_batch)
        # Dimensions along which the rest joints vary index separate matrices ("own"); the others
        # are folded into the rows of each product ("shared").
        own = [d for d in range(len(batch)) if rest_dims[d] != 1]
        shared = [d for d in range(len(batch)) if rest_dims[d] == 1]
        rot = rot.permute(*own, *shared, -3, -2, -1)
        own_shape = [batch[d] for d in own]
        shared_shape = [batch[d] for d in shared]
        rows = rot.reshape(math.prod(own_shape), math.prod(shared_shape), num, 3, 3)
        rows = rows.transpose(-3, -2).reshape(
            rows.shape[0], -1, num * 3
        )  # (B, F*3, J*3): [f, a] x [i, b]
        offsets = self._path_offsets(rest.reshape(-1, num, 3))  # (B, J_k, J_i, 3)
        offsets = offsets.reshape(offsets.shape[0], num, num * 3).transpose(-1, -2)  # (B, J*3, J)
        summed = torch.matmul(rows, offsets)  # (B, F*3, J)
        # Return a contiguous (..., J, 3): a strided result slows every op downstream (losses,
        # their backward) by more than this copy costs.
        summed = summed.reshape(*own_shape, *shared_shape, 3, num).transpose(-1, -2)
        order = own + shared
        summed = summed.permute(*[order.index(d) for d in range(len(batch))], -2, -1)
        return summed.contiguous() + root[..., None, :]

    # ------------------------------------------------------------------ structure features
    def virtual_anchors(
        self, rot_global: torch.Tensor, positions: torch.Tensor, distance: float = 0.05
    ) -> torch.Tensor:
        """Six virtual anchor points per joint, ``q_k +- distance * (axis of G_k)``: ``(..., J, 6, 3)``.

        Anchor order per joint: +x, -x, +y, -y, +z, -z of the joint's own frame. They make a joint's
        orientation visible to a position loss (the paper's joint-structure constraint ``L_j``);
        the official code uses a box of half-size 0.05 m.
        """
        self._check_rotations(rot_global, "rot_global")
        axes = rot_global.transpose(-1, -2)  # rows = the columns of G_k, i.e. the joint's axes
        offsets = torch.stack((axes, -axes), dim=-2).reshape(*axes.shape[:-2], 6, 3)
        return positions[..., None, :] + distance * offsets

    def bone_directions(self, rot_global: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
        """Unit directions of the J-1 bones, ``normalize(G_p(k) b_k)``: ``(..., J-1, 3)``.

        Computed from global rotations alone, with no positions, so the angular-matrix constraint
        does not route through the FK of either representation.
        """
        self._check_rotations(rot_global, "rot_global")
        rest = self._rest_like(rot_global)
        parents = list(self.parents[1:])
        bones = rest[..., 1:, :] - rest[..., parents, :]
        rotated = (rot_global[..., parents, :, :] @ bones[..., None]).squeeze(-1)
        return F.normalize(rotated, dim=-1, eps=eps)


def angular_matrix(directions: torch.Tensor) -> torch.Tensor:
    """Cosines between every pair of unit bone directions: ``(..., B, 3)`` -> ``(..., B, B)``.

    The paper's angular (skeleton-structure) matrix: a pose's bone-pair angles in one tensor; its
    cost is quadratic in the number of bones.
    """
    return directions @ directions.transpose(-1, -2)


def angular_matrix_difference(directions: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """``angular_matrix(directions) - angular_matrix(reference)``, both ``(..., B, 3)`` ->
    ``(..., B, B)``, as one product ``[d, r] [d, -r]^T``: neither matrix is formed on its own,
    which saves a quadratic-size tensor and a pass over it (the angular loss, every step)."""
    return torch.cat((directions, reference), dim=-1) @ torch.cat(
        (directions, -reference), dim=-1
    ).transpose(-1, -2)


# ---------------------------------------------------------------------- rest joint files
def load_rest_joint_table(path: str | Path) -> dict[int, np.ndarray]:
    """Per-speaker rest joints ``{speaker id: (55, 3) float32}`` from a ``.mat`` or ``.npz`` file.

    The file holds one ``(55, 3)`` array per speaker, keyed by the speaker id (``'1'`` .. ``'30'``),
    as in the GlobalDiff authors' ``rest_joint_position.mat``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"rest joint file not found: {path}")
    try:
        if path.suffix == ".mat":
            import scipy.io

            raw = {k: v for k, v in scipy.io.loadmat(path).items() if not k.startswith("__")}
        elif path.suffix == ".npz":
            with np.load(path) as data:
                raw = {k: data[k] for k in data.files}
        else:
            raise ValueError(f"unsupported rest joint file type {path.suffix!r} (use .mat or .npz)")
    except (OSError, ValueError) as error:
        raise ValueError(f"cannot read rest joints from {path}: {error}") from error
    table = {}
    for key, value in raw.items():
        try:
            speaker = int(key)
        except ValueError:
            raise ValueError(
                f"{path}: key {key!r} is not a speaker id; a per-speaker rest joint file has one "
                "(55, 3) array per integer speaker id"
            ) from None
        table[speaker] = _validated_rest_joints(np.asarray(value), f"{path} [speaker {speaker}]")
    if not table:
        raise ValueError(f"{path} holds no rest joints")
    return table


def load_rest_joints(path: str | Path, speaker: int | None = None) -> np.ndarray:
    """Rest joints ``(55, 3)`` float32 from a file.

    ``.npy``: one ``(55, 3)`` array. ``.mat`` / ``.npz``: a per-speaker table (see
    :func:`load_rest_joint_table`), from which ``speaker`` picks one; a single-array ``.npz`` needs
    no speaker.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"rest joint file not found: {path}")
    if path.suffix == ".npy":
        try:
            array = np.load(path)
        except (OSError, ValueError) as error:
            raise ValueError(f"cannot read rest joints from {path}: {error}") from error
        return _validated_rest_joints(array, str(path))
    if path.suffix == ".npz" and speaker is None:
        with np.load(path) as data:
            if len(data.files) == 1:
                return _validated_rest_joints(data[data.files[0]], str(path))
    table = load_rest_joint_table(path)
    if speaker is None:
        if len(table) == 1:
            return next(iter(table.values()))
        raise ValueError(f"{path} holds rest joints of {len(table)} speakers: pass a speaker id")
    if speaker not in table:
        raise KeyError(f"speaker {speaker} not in {path}; available: {sorted(table)}")
    return table[speaker]


def _validated_rest_joints(array: np.ndarray, where: str) -> np.ndarray:
    if array.shape != (SMPLX_NUM_JOINTS, 3):
        raise ValueError(f"{where}: rest joints must have shape (55, 3), got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{where}: rest joints contain NaN or infinite values")
    return array.astype(np.float32)
