"""SMPL-X face vertices for the face metrics, computed the way EMAGE computes them.

EMAGE's face MSE and LVD (PantoMatrix ``emage_evaltools``, ``get_motion_rep_numpy(...,
expression_only=True, betas=betas)``) are taken on the vertices of the SMPL-X 2020 neutral mesh
(``SMPLX_NEUTRAL_2020.npz``, 300 shape and 100 expression directions, no face contour, no hand
PCA) driven by the recording's own ``betas``, the jaw's axis-angle and the 100 FLAME expression
coefficients; global orientation, body, hands, eyes and translation are zero. Vertices weigh each
coefficient by how much it moves the face. Prediction and ground truth both take the ground-truth
recording's betas, so only the face motion differs between them.

This needs the optional ``smplx`` package (``pip install 'globaldiff[smplx]'``) and the SMPL-X
model file on disk; nothing is downloaded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["SmplxFaceVertices"]

_NUM_EXPRESSIONS = 100
# Every other SMPL-X input and its width; all are passed as explicit zeros, because SMPL-X falls
# back to its own (possibly non-zero) member parameters for any input left out.
_ZERO_INPUTS = {
    "global_orient": 3,
    "body_pose": 63,
    "left_hand_pose": 45,
    "right_hand_pose": 45,
    "leye_pose": 3,
    "reye_pose": 3,
    "transl": 3,
}


def _import_smplx():
    try:
        import smplx
    except ImportError as error:
        raise ImportError(
            "face metrics on SMPL-X vertices need the optional 'smplx' package: "
            "pip install 'globaldiff[smplx]' (or leave face_model_path unset to use coefficients)"
        ) from error
    return smplx


def smplx_model_file(model_path: Path, gender: str, setting: str = "face_model_path") -> Path:
    """The SMPL-X npz: ``model_path`` itself, ``model_path/smplx/SMPLX_{GENDER}.npz`` (the layout
    ``smplx.create`` expects) or ``model_path/SMPLX_{GENDER}.npz``; ``setting`` names the option
    that gave it, in the messages."""
    name = f"SMPLX_{gender.upper()}.npz"
    if not model_path.exists():
        raise FileNotFoundError(
            f"SMPL-X model not found at {model_path} ({setting}): download the SMPL-X model "
            f"files and pass the folder that holds smplx/{name} (or the file itself)"
        )
    if model_path.is_file():
        return model_path
    candidates = (model_path / "smplx" / name, model_path / name)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"no SMPL-X model file {name} in {model_path} ({setting}): expected "
        f"{candidates[0]} (or {candidates[1]}); the EMAGE face metrics use the SMPL-X 2020 "
        "neutral model, SMPLX_NEUTRAL_2020.npz, with 300 shape and 100 expression components"
    )


def _dtype_and_device(model: Any) -> tuple[torch.dtype, torch.device]:
    if isinstance(model, torch.nn.Module):
        for tensor in (*model.buffers(), *model.parameters()):
            if tensor.is_floating_point():
                return tensor.dtype, tensor.device
    return torch.float32, torch.device("cpu")


class SmplxFaceVertices:
    """``(jaw_pose (T, 3), expressions (T, 100), betas)`` -> vertices ``(T, V, 3)`` of SMPL-X.

    ``model_path`` is the folder holding ``smplx/SMPLX_NEUTRAL_2020.npz`` (or the file itself);
    the model is built as EMAGE builds it (``gender="NEUTRAL_2020"``, ``num_betas=300``, 100
    expression coefficients, ``use_face_contour=False``, ``use_pca=False``). ``chunk`` frames go
    through the model at a time to bound memory. :meth:`from_model` wraps an already built model
    (anything with SMPL-X's keyword call interface returning an object with ``.vertices``).
    """

    def __init__(
        self,
        model_path: str | Path,
        gender: str = "NEUTRAL_2020",
        num_betas: int = 300,
        chunk: int = 256,
    ) -> None:
        smplx = _import_smplx()
        model_file = smplx_model_file(Path(model_path), gender)
        model = smplx.create(
            str(model_file), model_type="smplx", gender=gender, use_face_contour=False,
            num_betas=num_betas, num_expression_coeffs=_NUM_EXPRESSIONS, ext="npz",
            use_pca=False,
        ).eval()  # fmt: skip
        if model.num_betas != num_betas or model.num_expression_coeffs != _NUM_EXPRESSIONS:
            raise ValueError(
                f"{model_file} has {model.num_betas} shape and {model.num_expression_coeffs} "
                f"expression components, the face metrics need {num_betas} and "
                f"{_NUM_EXPRESSIONS}: use SMPLX_NEUTRAL_2020.npz (the model BEAT2 was fitted with)"
            )
        self._setup(model, num_betas, chunk)

    @classmethod
    def from_model(
        cls, model: Any, num_betas: int | None = None, chunk: int = 256
    ) -> SmplxFaceVertices:
        """Wrap a built model; ``num_betas`` defaults to ``model.num_betas`` (else 300)."""
        self = cls.__new__(cls)
        if num_betas is None:
            num_betas = int(getattr(model, "num_betas", 300))
        if isinstance(model, torch.nn.Module):
            model = model.eval()
        self._setup(model, num_betas, chunk)
        return self

    def _setup(self, model: Any, num_betas: int, chunk: int) -> None:
        if chunk < 1:
            raise ValueError(f"chunk must be at least 1 frame, got {chunk}")
        self.model, self.num_betas, self.chunk = model, num_betas, chunk

    def full_betas(self, betas: torch.Tensor | np.ndarray | None) -> torch.Tensor:
        """``(num_betas,)`` float64: ``betas`` zero-padded to ``num_betas`` (zeros for ``None``)."""
        full = torch.zeros(self.num_betas, dtype=torch.float64)
        if betas is None:
            return full
        betas = torch.as_tensor(betas).detach().cpu().to(torch.float64)
        if betas.ndim == 2 and betas.shape[0] == 1:
            betas = betas[0]
        if betas.ndim != 1:
            raise ValueError(
                f"betas must be one recording's shape vector (B,), got shape {tuple(betas.shape)}"
            )
        if len(betas) > self.num_betas:
            raise ValueError(
                f"got {len(betas)} betas, the SMPL-X model takes at most {self.num_betas}"
            )
        full[: len(betas)] = betas
        return full

    @torch.no_grad()
    def __call__(
        self,
        jaw_pose: torch.Tensor,
        expressions: torch.Tensor,
        betas: torch.Tensor | np.ndarray | None = None,
    ) -> torch.Tensor:
        """Vertices ``(T, V, 3)`` (the model's dtype, on ``jaw_pose``'s device) for ``jaw_pose``
        ``(T, 3)`` axis-angle, ``expressions`` ``(T, 100)`` and the recording's ``betas``
        (``(B,)`` with ``B <= num_betas``, zero-padded; ``None`` for the mean shape)."""
        jaw_pose, expressions = torch.as_tensor(jaw_pose), torch.as_tensor(expressions)
        frames = len(jaw_pose)
        if jaw_pose.shape != (frames, 3):
            raise ValueError(f"jaw_pose must be (T, 3) axis-angle, got {tuple(jaw_pose.shape)}")
        if expressions.shape != (frames, _NUM_EXPRESSIONS):
            raise ValueError(
                f"expressions must be ({frames}, {_NUM_EXPRESSIONS}) like jaw_pose, "
                f"got {tuple(expressions.shape)}"
            )
        dtype, device = _dtype_and_device(self.model)
        shape = self.full_betas(betas).to(device=device, dtype=dtype)
        out = []
        for start in range(0, frames, self.chunk):
            jaw = jaw_pose[start : start + self.chunk].to(device=device, dtype=dtype)
            expression = expressions[start : start + self.chunk].to(device=device, dtype=dtype)
            n = len(jaw)
            # The recording's betas on every frame, the jaw and the expressions; zeros elsewhere.
            zeros = {name: jaw.new_zeros(n, width) for name, width in _ZERO_INPUTS.items()}
            output = self.model(
                betas=shape.repeat(n, 1), expression=expression, jaw_pose=jaw, **zeros
            )
            out.append(output.vertices)
        if not out:
            raise ValueError("no frames to compute vertices for")
        return torch.cat(out).to(jaw_pose.device)

    @torch.no_grad()
    def rest_joints(self, betas: torch.Tensor | np.ndarray | None = None) -> torch.Tensor:
        """The 55 SMPL-X joints ``(55, 3)`` in the rest pose for the recording's ``betas`` (zero
        pose, expressions and translation): the skeleton BEAT2's evaluation places the body with
        (``get_motion_rep_numpy`` calls SMPL-X with the recording's betas)."""
        dtype, device = _dtype_and_device(self.model)
        shape = self.full_betas(betas).to(device=device, dtype=dtype)[None]
        zeros = {name: shape.new_zeros(1, width) for name, width in _ZERO_INPUTS.items()}
        output = self.model(
            betas=shape, expression=shape.new_zeros(1, _NUM_EXPRESSIONS),
            jaw_pose=shape.new_zeros(1, 3), return_verts=False, **zeros,
        )  # fmt: skip
        joints = output.joints[0, :55]
        if joints.shape != (55, 3):
            raise ValueError(f"the SMPL-X model returned joints of shape {tuple(joints.shape)}")
        return joints.detach().cpu().double()
