"""The two-stream generator and the face branch: shapes, sizes, conditioning."""

from __future__ import annotations

import pytest
import torch

from globaldiff.models import FaceTransformer, TwoStreamFlowNet, body_hand_merge, body_hand_split


def test_paper_and_small_sizes():
    paper = TwoStreamFlowNet(audio_dim=67, width=384, depth=6, heads=8)
    small = TwoStreamFlowNet(audio_dim=67, width=128, depth=2, heads=4)
    count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert 40e6 < count(paper) < 50e6  # the paper's "about 43M"
    assert count(small) < 3e6
    assert len(paper.body.blocks) == len(paper.hands.blocks) == 6


def test_shapes_and_split():
    net = TwoStreamFlowNet(audio_dim=10, width=32, depth=1, heads=2)
    x = torch.randn(3, 60, 333)
    condition = (torch.randn(3, 60, 10), torch.tensor([1, 2, 30]), torch.randn(3, 8, 333))
    out = net(x, torch.rand(3), *condition, expressions=torch.randn(3, 60, 100))
    assert out.shape == (3, 60, 333)
    with pytest.raises(ValueError, match="takes 100 expression channels"):
        net(x, torch.rand(3), *condition)
    without = TwoStreamFlowNet(audio_dim=10, width=32, depth=1, heads=2, expression_dim=0)
    assert without(x, torch.rand(3), *condition).shape == (3, 60, 333)
    body, hands = body_hand_split(x)
    assert body.shape == (3, 60, 153) and hands.shape == (3, 60, 180)
    torch.testing.assert_close(body_hand_merge(body, hands), x)
    torch.testing.assert_close(hands, x[..., 150:330])


def test_expressions_reach_both_streams():
    torch.manual_seed(0)
    net = TwoStreamFlowNet(audio_dim=10, width=32, depth=1, heads=2)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.05 * torch.randn_like(p))
    args = (torch.randn(1, 20, 333), torch.rand(1), torch.randn(1, 20, 10), torch.tensor([1]))
    seed, expressions = torch.randn(1, 8, 333), torch.randn(1, 20, 100)
    a = net(*args, seed, expressions=expressions)
    b = net(*args, seed, expressions=expressions + 1.0)
    body_a, hands_a = body_hand_split(a)
    body_b, hands_b = body_hand_split(b)
    assert not torch.allclose(body_a, body_b) and not torch.allclose(hands_a, hands_b)


@pytest.mark.parametrize(
    "parts", [("audio", "speaker", "seed"), ("speaker",)], ids=["all", "speaker"]
)
def test_dropping_the_condition_changes_the_prediction_and_is_per_sample(parts):
    torch.manual_seed(0)
    net = TwoStreamFlowNet(
        audio_dim=10, width=32, depth=1, heads=2, expression_dim=0, droppable=parts
    )
    with torch.no_grad():
        for p in net.parameters():  # leave the zero-initialised gates: make every path active
            p.add_(0.05 * torch.randn_like(p))
    args = (
        torch.randn(2, 20, 333),
        torch.rand(2),
        torch.randn(2, 20, 10),
        torch.tensor([1, 2]),
        torch.randn(2, 8, 333),
    )
    full = net(*args)
    dropped = net(*args, drop=torch.tensor([True, False]))
    assert set(net.nulls) == set(parts)  # a null embedding only for what can be dropped
    assert not torch.allclose(full[0], dropped[0])
    torch.testing.assert_close(full[1], dropped[1])
    # the speaker alone: a dropped sample equals one whose speaker is replaced by the null one
    if parts == ("speaker",):
        condition = net.condition(*args[2:], drop=torch.tensor([True, False]))
        torch.testing.assert_close(condition.speaker[0], net.nulls["speaker"])
        kept = net.condition(*args[2:])
        torch.testing.assert_close(condition.audio, kept.audio)
        torch.testing.assert_close(condition.memory, kept.memory)


def test_face_branch_shapes():
    face = FaceTransformer(audio_dim=10, width=32, depth=1, heads=2)
    assert face(torch.randn(2, 60, 10), torch.tensor([1, 2])).shape == (2, 60, 100)
