"""The constraint losses: zero exactly at ground truth, positive away from it, switchable, differentiable."""

from __future__ import annotations

import pytest
import torch

from globaldiff.kinematics import Skeleton, random_rotation_matrix
from globaldiff.losses import ConstraintLosses, MotionGeometry
from globaldiff.representation import MotionRepresentation


def _motion(kind: str, batch=2, frames=12, seed=0):
    gen = torch.Generator().manual_seed(seed)
    rep = MotionRepresentation(kind)
    rot = random_rotation_matrix(batch, frames, 55, generator=gen)
    frames_ = rep.from_local_rotations(rot, torch.randn(batch, frames, 3, generator=gen))
    rest = Skeleton.smplx().rest_joints.expand(batch, 55, 3) + 0.01 * torch.randn(
        batch, 55, 3, generator=gen
    )
    return rep, frames_.float(), rest


def _call(losses, rep, pred, target, rest):
    return losses(pred, target, pred, target, 8, rest, rep)


def _fake_vae(frames):
    pooled = frames.unflatten(1, (-1, 2)).mean(2)
    return [pooled[..., :16], pooled.unflatten(1, (-1, 2)).mean(2)[..., :16]]


@pytest.mark.parametrize("merge_anchors", [True, False])
@pytest.mark.parametrize("kind", ["global", "local"])
def test_every_term_is_zero_at_ground_truth_and_positive_away(kind, merge_anchors):
    rep, target, rest = _motion(kind)
    losses = ConstraintLosses(merge_anchors=merge_anchors)
    losses.set_vae_encoder(_fake_vae)
    at_truth = _call(losses, rep, target.clone(), target, rest)
    assert set(at_truth) == {"loss", *ConstraintLosses.TERMS}
    for name, value in at_truth.items():
        assert value.item() == pytest.approx(0.0, abs=1e-6), name
    noisy = target + 0.05 * torch.randn_like(target)
    away = _call(losses, rep, noisy, target, rest)
    for name, value in away.items():
        assert value.item() > 1e-5, name


def test_weights_switch_terms_off_and_weight_the_total():
    rep, target, rest = _motion("global")
    noisy = target + 0.05 * torch.randn_like(target)
    only_simple = _call(
        ConstraintLosses(position=0, anchor=0, angular=0, latent=0, geodesic=0, seed=0),
        rep,
        noisy,
        target,
        rest,
    )
    assert set(only_simple) == {"loss", "simple"}
    doubled = _call(
        ConstraintLosses(simple=2, position=0, anchor=0, angular=0, latent=0, geodesic=0, seed=0),
        rep,
        noisy,
        target,
        rest,
    )
    torch.testing.assert_close(doubled["loss"], 2 * only_simple["simple"])
    with pytest.raises(ValueError, match="must be >= 0"):
        ConstraintLosses(anchor=-1)
    with pytest.raises(RuntimeError, match="no VAE encoder"):
        _call(ConstraintLosses(), rep, noisy, target, rest)


@pytest.mark.parametrize("kind", ["global", "local"])
def test_structure_terms_send_gradients_to_the_prediction(kind):
    rep, target, rest = _motion(kind)
    pred = (target + 0.05 * torch.randn_like(target)).requires_grad_(True)
    for term in ("position", "anchor", "angular"):
        weights = dict.fromkeys(ConstraintLosses.TERMS, 0.0) | {term: 1.0}
        pred.grad = None
        _call(ConstraintLosses(**weights), rep, pred, target, rest)["loss"].backward()
        assert pred.grad is not None and pred.grad[..., :330].abs().sum() > 0, term


def test_geometry_uses_the_representations_own_kinematics():
    for kind in ("global", "local"):
        rep, frames, rest = _motion(kind, frames=4)
        geometry = MotionGeometry(frames.double(), rest.double(), rep)
        skeleton = Skeleton.smplx(rest.double()[:, None])
        expected = skeleton.positions_from_local(
            rep.local_rotations(frames.double()), rep.split(frames.double())[1]
        )
        torch.testing.assert_close(geometry.positions, expected)
        assert geometry.anchors.shape == (2, 4, 55, 6, 3) and geometry.angular.shape == (
            2,
            4,
            54,
            54,
        )


def test_merged_anchors_are_the_official_mean_over_all_points_with_their_dynamics():
    """anchor=1: one smooth-L1 over the 55 joints and 330 anchors, positions + 10 x (vel + acc)
    over all 385 points; anchor=0: the joints alone (the ablation row "global")."""
    import torch.nn.functional as F

    rep, target, rest = _motion("global")
    noisy = target + 0.05 * torch.randn_like(target)
    off = dict(simple=0, angular=0, latent=0, geodesic=0, seed=0)
    got = _call(ConstraintLosses(**off), rep, noisy, target, rest)
    pred_geo, true_geo = MotionGeometry(noisy, rest, rep), MotionGeometry(target, rest, rep)
    p = torch.cat((pred_geo.positions, pred_geo.anchors.flatten(-3, -2)), dim=-2)
    q = torch.cat((true_geo.positions, true_geo.anchors.flatten(-3, -2)), dim=-2)

    def official(p, q):
        d = [F.smooth_l1_loss(p.diff(n=n, dim=1), q.diff(n=n, dim=1), beta=0.02) for n in (1, 2)]
        return F.smooth_l1_loss(p, q, beta=0.02) + 10 * (d[0] + d[1])

    torch.testing.assert_close(got["position"], official(p, q))
    torch.testing.assert_close(got["loss"], official(p, q))  # the anchors counted once
    torch.testing.assert_close(got["anchor"], official(p[..., 55:, :], q[..., 55:, :]))
    no_anchor = _call(ConstraintLosses(anchor=0, **off), rep, noisy, target, rest)
    torch.testing.assert_close(no_anchor["loss"], official(p[..., :55, :], q[..., :55, :]))
    # the leaf joints' rotations reach the merged term through their anchors' dynamics
    leaf_only = target.clone()
    leaf_only[..., 22 * 6 : 23 * 6] += 0.05  # jaw (a leaf): its position does not move
    assert _call(ConstraintLosses(anchor=0, **off), rep, leaf_only, target, rest)["loss"] < 1e-6
    assert _call(ConstraintLosses(**off), rep, leaf_only, target, rest)["loss"] > 1e-5


def test_geodesic_and_seed_terms_follow_the_official_definitions():
    from globaldiff.kinematics import geodesic_angle

    rep, target, rest = _motion("global")
    noisy = target + 0.05 * torch.randn_like(target)
    off = dict(simple=0, position=0, anchor=0, angular=0, latent=0)
    got = _call(ConstraintLosses(**off), rep, noisy, target, rest)

    def distance(a, b):
        angle = geodesic_angle(rep.rotations(a), rep.rotations(b)).mean()
        return angle + (rep.split(a)[1] - rep.split(b)[1]).abs().mean()

    torch.testing.assert_close(got["geodesic"], distance(noisy, target))
    torch.testing.assert_close(got["seed"], distance(noisy[:, :8], target[:, :8]))
    torch.testing.assert_close(got["loss"], 1e-3 * got["geodesic"] + 0.1 * got["seed"])


@pytest.mark.parametrize("kind", ["global", "local"])
def test_structure_terms_equal_their_direct_formulas_values_and_gradients(kind):
    """The residual forms (anchors of the differences, one product for the two angular matrices)
    give what the direct formulas give, gradients too."""
    import torch.nn.functional as F

    from globaldiff.kinematics import angular_matrix, angular_matrix_difference

    rep, target, rest = _motion(kind)
    noisy = (target + 0.05 * torch.randn_like(target)).requires_grad_(True)
    off = dict(simple=0, position=0, anchor=0, angular=0, latent=0, geodesic=0, seed=0)
    pred_geo, true_geo = MotionGeometry(noisy, rest, rep), MotionGeometry(target, rest, rep)
    angular = _call(ConstraintLosses(**{**off, "angular": 1}), rep, noisy, target, rest)
    torch.testing.assert_close(angular["angular"], F.l1_loss(pred_geo.angular, true_geo.angular))
    # Its gradient through the difference matrix (the L1's own subgradient is arbitrary where
    # two bones' cosine is the same in both motions, as for siblings, which share a rotation).
    ours = angular_matrix_difference(pred_geo.bone_directions, true_geo.bone_directions)
    direct = pred_geo.angular - true_geo.angular
    torch.testing.assert_close(ours, direct, rtol=1e-5, atol=1e-6)
    cotangent = torch.randn_like(direct)
    grad_ours = torch.autograd.grad(ours, noisy, cotangent, retain_graph=True)[0]
    grad_direct = torch.autograd.grad(direct, noisy, cotangent, retain_graph=True)[0]
    # float32 rounding of sums over all bone pairs, on the gradient's own scale
    torch.testing.assert_close(
        grad_ours, grad_direct, rtol=1e-4, atol=1e-6 * grad_direct.abs().max()
    )
    anchor = _call(
        ConstraintLosses(**{**off, "anchor": 1, "merge_anchors": False}), rep, noisy, target, rest
    )["anchor"]
    direct_anchor = F.smooth_l1_loss(pred_geo.anchors, true_geo.anchors, beta=0.02)
    torch.testing.assert_close(anchor, direct_anchor)
    torch.testing.assert_close(
        torch.autograd.grad(anchor, noisy)[0],
        torch.autograd.grad(direct_anchor, noisy)[0],
        rtol=1e-4, atol=1e-7,
    )  # fmt: skip
    assert torch.equal(angular_matrix(pred_geo.bone_directions), pred_geo.angular)


def test_hand_written_gradients_equal_autograds_of_the_same_formulas():
    """L_s and the position term's dynamics have their backward written out (speed); their values
    and gradients are autograd's through the direct formulas, for predictions and targets."""
    import torch.nn.functional as F

    from globaldiff.kinematics import angular_matrix_difference
    from globaldiff.losses import _AngularMatrixL1, _smooth_l1_with_dynamics

    gen = torch.Generator().manual_seed(0)
    directions = F.normalize(torch.randn(3, 5, 54, 3, generator=gen, dtype=torch.float64), dim=-1)
    reference = F.normalize(torch.randn(3, 5, 54, 3, generator=gen, dtype=torch.float64), dim=-1)
    directions.requires_grad_(True), reference.requires_grad_(True)
    ours = _AngularMatrixL1.apply(directions, reference)
    direct = angular_matrix_difference(directions, reference).abs().mean()
    torch.testing.assert_close(ours, direct)
    for got, want in zip(
        torch.autograd.grad(ours, (directions, reference)),
        torch.autograd.grad(direct, (directions, reference)),
        strict=True,
    ):
        torch.testing.assert_close(got, want)
    # in float32 at a training batch's size (32 x 60 frames, ~6 M pairs): the mean stays accurate
    big = F.normalize(torch.randn(32, 60, 54, 3, generator=gen), dim=-1)
    big_reference = F.normalize(torch.randn(32, 60, 54, 3, generator=gen), dim=-1)
    exact = angular_matrix_difference(big.double(), big_reference.double()).abs().mean()
    torch.testing.assert_close(
        _AngularMatrixL1.apply(big, big_reference).double(), exact, rtol=1e-6, atol=0
    )

    def smooth_l1(x, beta):
        return F.smooth_l1_loss(x, torch.zeros_like(x), beta=beta)

    for beta in (0.02, 0.0):  # 0: plain L1
        residual = (
            0.05 * torch.randn(4, 7, 5, 3, generator=gen, dtype=torch.float64)
        ).requires_grad_()
        ours = _smooth_l1_with_dynamics(residual, beta, 10.0)
        velocity = residual.diff(dim=1)
        direct = smooth_l1(residual, beta) + 10.0 * (
            smooth_l1(velocity, beta) + smooth_l1(velocity.diff(dim=1), beta)
        )
        torch.testing.assert_close(ours, direct, rtol=0, atol=0)  # the same forward ops
        torch.testing.assert_close(
            torch.autograd.grad(ours, residual)[0], torch.autograd.grad(direct, residual)[0]
        )
    # two frames: no second difference, the plain term
    short = torch.randn(2, 2, 5, 3, generator=gen)
    torch.testing.assert_close(_smooth_l1_with_dynamics(short, 0.02, 10.0), smooth_l1(short, 0.02))


def test_hand_written_terms_under_bf16_autocast_compute_in_float32():
    """trainer=gpu trains under bf16-mixed: the hand-written terms run in float32 inside autocast
    (as smooth-L1 does) and hand back gradients in each input's dtype; the whole constraint loss
    goes backward under it."""
    import torch.nn.functional as F

    from globaldiff.losses import _AngularMatrixL1, _smooth_l1_with_dynamics

    gen = torch.Generator().manual_seed(1)
    directions = F.normalize(torch.randn(2, 4, 54, 3, generator=gen), dim=-1).requires_grad_()
    reference = F.normalize(torch.randn(2, 4, 54, 3, generator=gen), dim=-1)
    residual = (0.05 * torch.randn(2, 6, 5, 3, generator=gen)).bfloat16().requires_grad_()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        angular = _AngularMatrixL1.apply(directions, reference)
        dynamics = _smooth_l1_with_dynamics(residual, 0.02, 10.0)
    assert angular.dtype == dynamics.dtype == torch.float32
    torch.testing.assert_close(angular, _AngularMatrixL1.apply(directions, reference))
    torch.testing.assert_close(dynamics, _smooth_l1_with_dynamics(residual.float(), 0.02, 10.0))
    (angular + dynamics).backward()
    assert directions.grad.dtype == torch.float32 and residual.grad.dtype == torch.bfloat16

    rep, target, rest = _motion("global")
    noisy = (target + 0.05 * torch.randn_like(target)).requires_grad_(True)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        terms = _call(ConstraintLosses(latent=0), rep, noisy @ torch.eye(333), target, rest)
    terms["loss"].backward()
    assert torch.isfinite(noisy.grad).all() and noisy.grad.abs().sum() > 0
