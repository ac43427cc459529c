"""The multi-level constraint losses of GlobalDiff, each its own module.

Every term compares a predicted clean motion with the ground truth and is zero exactly at the
ground truth. Terms that need geometry (positions, anchors, bone directions) share one
:class:`MotionGeometry` per motion, so positions are computed once per step, through the
representation: the additive global form for global rotations, chained FK for local ones.

| term | paper | what it compares | default weight (official code) |
|---|---|---|---|
| ``simple`` | L_simple | frames in the network's space (raw by default), MSE | 1 |
| ``position`` | L_pos | joint positions, smooth-L1 (beta 0.02) + 10 x (velocity + acceleration) | 1 |
| ``anchor`` | L_j | 6 virtual anchors per joint, inside the position term (below) | 1 |
| ``angular`` | L_s | bone-pair cosine matrices, L1 | 1 |
| ``latent`` | L_m | frozen VAE encoder means at both scales, smooth-L1 (beta 0.02) | 0.2 per scale |
| ``geodesic`` | - | rotation angles (radians) + L1 on the root translation, all frames | 1e-3 |
| ``seed`` | - | the same geodesic + L1 on the first seed frames | 0.1 |

Anchors (``merge_anchors=True``, the official code): the 330 anchors join the 55 joints as points
of one position term, so the anchors' positions *and* their velocities and accelerations are
constrained, and with them every joint's orientation, the 15 leaf joints' included. ``anchor`` is
then the anchors' weight inside that term: each part is a mean over its points, and the term is
``(55 L_joints + anchor 330 L_anchors) / (55 + anchor 330)``, which is the official mean over all
385 points at ``anchor=1`` and the joints alone at ``anchor=0`` (the ablation row "global").
``merge_anchors=False`` keeps L_j a separate, position-only term weighted by ``anchor``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import cached_property

import torch
import torch.nn.functional as F
from torch import nn

from .catalog import LOSS_TERM_NAMES, LOSS_TERMS
from .kinematics import Skeleton, angular_matrix, angular_matrix_difference, geodesic_angle
from .representation import MotionRepresentation

__all__ = [
    "AnchorLoss",
    "AngularMatrixLoss",
    "ConstraintLosses",
    "GeodesicLoss",
    "LatentLoss",
    "MotionGeometry",
    "PositionLoss",
    "SeedLoss",
    "SimpleLoss",
]


class MotionGeometry:
    """Lazily computed geometry of raw motion frames ``(B, T, 333)`` on per-window skeletons.

    ``rest_joints`` is ``(B, 55, 3)``; everything is computed on first use and cached.
    """

    def __init__(
        self,
        frames: torch.Tensor,
        rest_joints: torch.Tensor,
        representation: MotionRepresentation,
        anchor_distance: float = 0.05,
    ) -> None:
        self.frames, self.representation, self.anchor_distance = (
            frames,
            representation,
            anchor_distance,
        )
        self.skeleton = Skeleton.smplx(rest_joints[:, None])

    @cached_property
    def rotations(self) -> torch.Tensor:
        return self.representation.rotations(self.frames)  # (B, T, 55, 3, 3) in its own kind

    @cached_property
    def global_rotations(self) -> torch.Tensor:
        if self.representation.kind == "global":
            return self.rotations
        return self.skeleton.local_to_global(self.rotations)

    @cached_property
    def positions(self) -> torch.Tensor:
        """``(B, T, 55, 3)``: additive form for global frames, chained FK for local ones."""
        translation = self.representation.split(self.frames)[1]
        if self.representation.kind == "global":
            return self.skeleton.positions_from_global(self.rotations, translation)
        rot_global, positions = self.skeleton.forward_kinematics(self.rotations, translation)
        self.__dict__["global_rotations"] = rot_global  # the chain computed both
        return positions

    @cached_property
    def anchors(self) -> torch.Tensor:
        """``(B, T, 55, 6, 3)``."""
        return self.skeleton.virtual_anchors(
            self.global_rotations, self.positions, self.anchor_distance
        )

    def anchor_residuals(self, target: MotionGeometry) -> torch.Tensor:
        """``self.anchors - target.anchors``, ``(B, T, 55, 6, 3)``, without building either.

        Anchors are linear in (rotation, position), so their difference is the anchors of the
        differences: one tensor of 330 points per frame instead of three.
        """
        return self.skeleton.virtual_anchors(
            self.global_rotations - target.global_rotations,
            self.positions - target.positions,
            self.anchor_distance,
        )

    @cached_property
    def bone_directions(self) -> torch.Tensor:
        """``(B, T, 54, 3)`` unit bone directions."""
        return self.skeleton.bone_directions(self.global_rotations)

    @cached_property
    def angular(self) -> torch.Tensor:
        """``(B, T, 54, 54)`` bone-pair cosines."""
        return angular_matrix(self.bone_directions)


class SimpleLoss(nn.Module):
    """L_simple: MSE between predicted and true clean samples in the network's space (raw frames
    by default; per-channel normalised ones with ``motion_normalization="channel"``)."""

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return F.mse_loss(pred, target)


def _smooth_l1(residual: torch.Tensor, beta: float) -> torch.Tensor:
    """``F.smooth_l1_loss(p, q)`` given ``p - q``."""
    return F.smooth_l1_loss(residual, residual.new_zeros(()).expand_as(residual), beta=beta)


def _smooth_l1_with_dynamics(
    residual: torch.Tensor, beta: float, derivative_weight: float
) -> torch.Tensor:
    """Smooth-L1 of point residuals ``p - q`` ``(B, T, N, 3)`` plus ``derivative_weight`` x that
    of their first and second time differences.

    Time differences are linear, so the velocity and acceleration residuals are those of the
    position residual: the ground truth's derivatives are never formed.
    """
    if residual.shape[1] > 2 and derivative_weight:
        return _SmoothL1WithDynamics.apply(residual, beta, derivative_weight)
    return _smooth_l1(residual, beta)


def _at_least_float32(tensor: torch.Tensor) -> torch.Tensor:
    """``tensor`` in float32 if it is in a lower precision (autocast's), else as it is."""
    return tensor.float() if tensor.dtype in (torch.float16, torch.bfloat16) else tensor


def _smooth_l1_gradient(residual: torch.Tensor, beta: float, scale: torch.Tensor) -> torch.Tensor:
    """``scale`` x the derivative of smooth-L1 at ``residual``: ``clamp(r / beta, -1, 1)``."""
    if beta > 0:
        return residual.clamp(-beta, beta).mul_(scale / beta)
    return torch.sign(residual).mul_(scale)


def _add_time_difference_transpose(into: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
    """``into + D^T grad`` for ``D``, the time difference along dim 1: ``grad (B, T-1, ...)``
    flows back to both frames of each difference, ``-`` to the earlier, ``+`` to the later."""
    into[:, 1:] += grad
    into[:, :-1] -= grad
    return into


class _SmoothL1WithDynamics(torch.autograd.Function):
    """:func:`_smooth_l1_with_dynamics` with its gradient written out. The forward values are
    ``F.smooth_l1_loss``'s; autograd's backward of the two time differences builds and fills a
    zero tensor per slice (six full-size passes for each of the joints' and the anchors' terms,
    the anchors' being ``(B, T, 330, 3)``), which this replaces with in-place slice updates.

    The maths runs in float32 or above whatever the autocast (as ``F.smooth_l1_loss`` does under
    it); the gradient comes back in the residual's own dtype."""

    @staticmethod
    def forward(ctx, residual: torch.Tensor, beta: float, derivative_weight: float) -> torch.Tensor:
        with torch.autocast(residual.device.type, enabled=False):
            points = _at_least_float32(residual)
            velocity = points.diff(dim=1)
            acceleration = velocity.diff(dim=1)
            loss = _smooth_l1(points, beta) + derivative_weight * (
                _smooth_l1(velocity, beta) + _smooth_l1(acceleration, beta)
            )
        ctx.save_for_backward(points, velocity, acceleration)
        ctx.beta, ctx.derivative_weight, ctx.dtype = beta, derivative_weight, residual.dtype
        return loss

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, None, None]:
        points, velocity, acceleration = ctx.saved_tensors
        beta, weight, grad = ctx.beta, ctx.derivative_weight, grad.to(points.dtype)
        grad_velocity = _smooth_l1_gradient(velocity, beta, grad * weight / velocity.numel())
        _add_time_difference_transpose(
            grad_velocity,
            _smooth_l1_gradient(acceleration, beta, grad * weight / acceleration.numel()),
        )
        grad_points = _smooth_l1_gradient(points, beta, grad / points.numel())
        grad_points = _add_time_difference_transpose(grad_points, grad_velocity)
        return grad_points.to(ctx.dtype), None, None


class PositionLoss(nn.Module):
    """L_pos: joint positions plus ``derivative_weight`` x (velocity + acceleration), smooth-L1.

    :meth:`parts` gives the joints' and the anchors' values separately; :meth:`merged` combines
    them as the official code's single term over all points (see the module docstring).
    """

    def __init__(self, beta: float = 0.02, derivative_weight: float = 10.0) -> None:
        super().__init__()
        self.beta, self.derivative_weight = beta, derivative_weight

    def forward(self, pred: MotionGeometry, target: MotionGeometry) -> torch.Tensor:
        return _smooth_l1_with_dynamics(
            pred.positions - target.positions, self.beta, self.derivative_weight
        )

    def parts(
        self, pred: MotionGeometry, target: MotionGeometry
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(joints, anchors)``: the term over the 55 joints and over their 330 anchors."""
        residuals = pred.anchor_residuals(target).flatten(-3, -2)  # (B, T, 330, 3)
        anchors = _smooth_l1_with_dynamics(residuals, self.beta, self.derivative_weight)
        return self(pred, target), anchors

    @staticmethod
    def merged(
        joints: torch.Tensor,
        anchors: torch.Tensor,
        joint_weight: float,
        anchor_weight: float,
        num_joints: int = 55,
        num_anchors: int = 330,
    ) -> torch.Tensor:
        """``(wj 55 L_joints + wa 330 L_anchors) / (55 + wa 330)``: the official mean over all 385
        points at ``wj = wa = 1``, the joints alone at ``wa = 0``."""
        share = anchor_weight * num_anchors
        return (joint_weight * num_joints * joints + share * anchors) / (num_joints + share)


class AnchorLoss(nn.Module):
    """L_j as a separate term (``merge_anchors=False``): the 6 virtual anchors per joint, smooth-L1
    on their positions only."""

    def __init__(self, beta: float = 0.02) -> None:
        super().__init__()
        self.beta = beta

    def forward(self, pred: MotionGeometry, target: MotionGeometry) -> torch.Tensor:
        return _smooth_l1(pred.anchor_residuals(target), self.beta)


class GeodesicLoss(nn.Module):
    """Mean rotation angle (radians) between predicted and true rotations, in the representation's
    own kind, plus L1 on the root translation, over the first ``frames`` frames (all by default).
    Reads the geometries' cached rotations: no second Gram-Schmidt."""

    def forward(
        self, pred: MotionGeometry, target: MotionGeometry, frames: int | None = None
    ) -> torch.Tensor:
        return self.reduce(self.frame_errors(pred, target), frames)

    @staticmethod
    def frame_errors(
        pred: MotionGeometry, target: MotionGeometry
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per frame: rotation angles ``(B, T, 55)`` and absolute translation errors ``(B, T, 3)``
        (computed once when both this term and the seed term are on)."""
        angles = geodesic_angle(pred.rotations, target.rotations)
        translation = (
            pred.representation.split(pred.frames)[1]
            - target.representation.split(target.frames)[1]
        ).abs()
        return angles, translation

    @staticmethod
    def reduce(errors: tuple[torch.Tensor, torch.Tensor], frames: int | None) -> torch.Tensor:
        """The term over the first ``frames`` frames of :meth:`frame_errors` (all for ``None``)."""
        angles, translation = errors
        return angles[:, :frames].mean() + translation[:, :frames].mean()


class _AngularMatrixL1(torch.autograd.Function):
    """``mean |angular_matrix(d) - angular_matrix(r)|`` for bone directions ``(..., B, 3)``, with
    its gradient written out: ``2 / N * sign(M) d`` (``M`` is symmetric). Autograd's own backward
    of ``abs().mean()`` through the product takes four passes over the ``(..., B, B)`` tensor
    (the mean's expansion, the sign, their product, the concatenation's two products); this takes
    one (the sign) and one product.

    The cosines are computed in float32 or above whatever the autocast (under bf16 autocast the
    product would round them to 3 digits); the gradients come back in the inputs' own dtypes."""

    @staticmethod
    def forward(ctx, directions: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        with torch.autocast(directions.device.type, enabled=False):
            directions32, reference32 = _at_least_float32(directions), _at_least_float32(reference)
            difference = angular_matrix_difference(directions32, reference32)
            # not linalg.vector_norm(ord=1): its float32 sum over the ~6 M entries is off by ~5e-4
            loss = difference.abs().mean()
        ctx.save_for_backward(difference, directions32, reference32)
        ctx.dtypes = directions.dtype, reference.dtype
        return loss

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        difference, directions, reference = ctx.saved_tensors
        sign = torch.sign(difference)
        scale = grad.to(difference.dtype) * (2.0 / difference.numel())
        grads = [None, None]
        for index, (points, factor) in enumerate(((directions, scale), (reference, -scale))):
            if ctx.needs_input_grad[index]:
                grads[index] = ((sign @ points) * factor).to(ctx.dtypes[index])
        return grads[0], grads[1]


class AngularMatrixLoss(nn.Module):
    """L_s: the skeleton-structure constraint, L1 between the 54 x 54 bone-pair cosine matrices."""

    def forward(self, pred: MotionGeometry, target: MotionGeometry) -> torch.Tensor:
        return _AngularMatrixL1.apply(pred.bone_directions, target.bone_directions)


class LatentLoss(nn.Module):
    """L_m: smooth-L1 (beta 0.02) between frozen motion-VAE encoder means of prediction and ground
    truth, per scale.

    ``encoder`` maps raw motion ``(B, T, 333)`` to a list of latent means (one per scale); it is
    frozen and gets no gradient, but the prediction does through it. Returns the per-scale losses
    summed, each scale weighted equally (the weight of the term applies per scale).
    """

    def __init__(
        self,
        encoder: Callable[[torch.Tensor], list[torch.Tensor]] | None = None,
        beta: float = 0.02,
    ) -> None:
        super().__init__()
        self.encoder, self.beta = encoder, beta

    def forward(self, pred_raw: torch.Tensor, target_raw: torch.Tensor) -> torch.Tensor:
        if self.encoder is None:
            raise RuntimeError(
                "the latent loss has no VAE encoder: pass vae_ckpt_path or set loss.latent=0"
            )
        with torch.no_grad():
            targets = self.encoder(target_raw)
        preds = self.encoder(pred_raw)
        return sum(
            F.smooth_l1_loss(p, t, beta=self.beta) for p, t in zip(preds, targets, strict=True)
        )


class SeedLoss(GeodesicLoss):
    """Seed consistency: the prediction's first ``frames`` frames against the true ones, with the
    geodesic + translation-L1 distance of :class:`GeodesicLoss`."""

    def forward(self, pred: MotionGeometry, target: MotionGeometry, frames: int) -> torch.Tensor:
        return super().forward(pred, target, frames)


class ConstraintLosses(nn.Module):
    """All terms with their weights; a weight of 0 switches a term off (it is not even computed).

    ``forward`` returns ``{"loss": weighted total, "<term>": unweighted value, ...}`` for the terms
    that are on. The latent term's weight applies per VAE scale, as in the official code. With
    ``merge_anchors`` (default) ``anchor`` weighs the anchors inside the position term:
    ``"position"`` is the merged term's value, its share of the total is
    :meth:`PositionLoss.merged` with ``position`` on the joints' part (so with ``position=0`` the
    anchors' part still counts), and ``"anchor"`` is the anchors' part alone, logged but not added
    a second time.
    """

    TERMS = LOSS_TERM_NAMES  # globaldiff.catalog.LOSS_TERMS: names, symbols, default weights

    def __init__(
        self,
        *,
        beta: float = 0.02,
        derivative_weight: float = 10.0,
        anchor_distance: float = 0.05,
        merge_anchors: bool = True,
        **weights: float,
    ) -> None:
        """``weights``: ``<term>=<weight>`` for the terms of :data:`globaldiff.catalog.LOSS_TERMS`
        (``simple``, ``position``, ``anchor``, ``angular``, ``latent``, ``geodesic``, ``seed``);
        a term not given keeps its default (the official code's)."""
        super().__init__()
        unknown = sorted(set(weights) - set(LOSS_TERM_NAMES))
        if unknown:
            raise TypeError(
                f"unknown loss terms {unknown}: the terms are {list(LOSS_TERM_NAMES)} "
                "(globaldiff.catalog.LOSS_TERMS)"
            )
        self.weights = {term.name: weights.get(term.name, term.weight) for term in LOSS_TERMS}
        for name, weight in self.weights.items():
            if weight < 0:
                raise ValueError(f"loss weight {name}={weight} must be >= 0")
        self.anchor_distance, self.merge_anchors = anchor_distance, bool(merge_anchors)
        self.beta, self.derivative_weight = beta, derivative_weight
        self.simple_loss, self.seed_loss, self.geodesic_loss = (
            SimpleLoss(),
            SeedLoss(),
            GeodesicLoss(),
        )
        self.position_loss = PositionLoss(beta, derivative_weight)
        self.anchor_loss, self.angular_loss = AnchorLoss(beta), AngularMatrixLoss()
        self.latent_loss = LatentLoss(beta=beta)

    @property
    def config(self) -> dict[str, float | bool]:
        """The constructor arguments (saved in generator checkpoints)."""
        return {
            **self.weights,
            "beta": self.beta,
            "derivative_weight": self.derivative_weight,
            "anchor_distance": self.anchor_distance,
            "merge_anchors": self.merge_anchors,
        }

    @property
    def needs_vae(self) -> bool:
        return self.weights["latent"] > 0

    def set_vae_encoder(self, encoder: Callable[[torch.Tensor], list[torch.Tensor]]) -> None:
        self.latent_loss.encoder = encoder

    def forward(
        self,
        pred: torch.Tensor,
        target: torch.Tensor,
        pred_raw: torch.Tensor,
        target_raw: torch.Tensor,
        seed_frames: int,
        rest_joints: torch.Tensor,
        representation: MotionRepresentation,
    ) -> Mapping[str, torch.Tensor]:
        """Frames ``(B, T, 333)`` in the network's space (``pred``, ``target``: what L_simple
        compares) and raw, the number of seed frames, rest joints ``(B, 55, 3)``."""
        weights = self.weights
        on = {name for name, weight in weights.items() if weight > 0}
        pred_geo = MotionGeometry(pred_raw, rest_joints, representation, self.anchor_distance)
        with torch.no_grad():
            target_geo = MotionGeometry(
                target_raw, rest_joints, representation, self.anchor_distance
            )
        merged = self.merge_anchors and "anchor" in on
        terms: dict[str, torch.Tensor] = {}
        contribution = {}  # weighted values, where a term's is not weight x value
        if "simple" in on:
            terms["simple"] = self.simple_loss(pred, target)
        if merged:
            joints, anchors = self.position_loss.parts(
                pred_geo, _materialised(target_geo, "positions", "global_rotations")
            )
            terms["position"] = PositionLoss.merged(joints, anchors, 1.0, weights["anchor"])
            contribution["position"] = PositionLoss.merged(
                joints, anchors, weights["position"], weights["anchor"]
            )
            # logged for the curves (the anchors' part alone); already inside the position term
            terms["anchor"], contribution["anchor"] = anchors, 0.0
        elif "position" in on:
            terms["position"] = self.position_loss(pred_geo, _materialised(target_geo, "positions"))
        if "anchor" in on and not self.merge_anchors:
            terms["anchor"] = self.anchor_loss(
                pred_geo, _materialised(target_geo, "positions", "global_rotations")
            )
        if "angular" in on:
            terms["angular"] = self.angular_loss(
                pred_geo, _materialised(target_geo, "bone_directions")
            )
        if "latent" in on:
            terms["latent"] = self.latent_loss(pred_raw, target_raw)
        if on & {"geodesic", "seed"}:  # one set of per-frame errors serves both terms
            errors = GeodesicLoss.frame_errors(pred_geo, _materialised(target_geo, "rotations"))
            if "geodesic" in on:
                terms["geodesic"] = GeodesicLoss.reduce(errors, None)
            if "seed" in on:
                terms["seed"] = GeodesicLoss.reduce(errors, seed_frames)
        total = sum(
            contribution[name] if name in contribution else weights[name] * value
            for name, value in terms.items()
        )
        return {"loss": total, **terms}


def _materialised(geometry: MotionGeometry, *attributes: str) -> MotionGeometry:
    """Compute ground-truth quantities without building a graph (they need no gradient)."""
    with torch.no_grad():
        for attribute in attributes:
            getattr(geometry, attribute)
    return geometry
