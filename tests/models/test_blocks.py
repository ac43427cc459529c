"""models/blocks.py: networks record their constructor arguments for checkpoints."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

from globaldiff.models.blocks import RecordsArguments
from globaldiff.models.evaluator import MotionAutoencoder
from globaldiff.models.face import FaceTransformer
from globaldiff.models.generator import TwoStreamFlowNet
from globaldiff.models.vae import MultiScaleMotionVAE


def test_config_is_every_argument_with_defaults_as_plain_data():
    net = TwoStreamFlowNet(
        7, width=16, depth=1, heads=2, droppable=OmegaConf.create(["speaker", "seed"])
    )
    assert net.config == {
        "audio_dim": 7, "num_speakers": 31, "width": 16, "depth": 1, "heads": 2, "dropout": 0.0,
        "max_frames": 512, "expression_dim": 100, "droppable": ["speaker", "seed"],
    }  # fmt: skip
    assert type(net.config["droppable"]) is list
    net.config["width"] = 99  # a copy: the record stays
    assert net.config["width"] == 16


@pytest.mark.parametrize(
    "build",
    [
        lambda: TwoStreamFlowNet(audio_dim=5, width=16, depth=1, heads=2),
        lambda: FaceTransformer(audio_dim=5, width=16, depth=1, heads=2),
        lambda: MultiScaleMotionVAE(width=16, latent_dim=8, depth=1, heads=2),
        lambda: MotionAutoencoder(input_dim=150, width=16),
    ],
)
def test_every_network_rebuilds_from_its_config(build):
    net = build()
    again = type(net)(**net.config)
    assert again.config == net.config
    assert [p.shape for p in again.parameters()] == [p.shape for p in net.parameters()]


def test_a_subclass_records_its_own_arguments():
    class Base(RecordsArguments, nn.Module):
        def __init__(self, width: int = 4) -> None:
            super().__init__()
            self.layer = nn.Linear(width, width)

    class Wider(Base):
        def __init__(self, width: int = 8, extra: int = 1) -> None:
            super().__init__(width)

    assert Base().config == {"width": 4} and Wider(extra=2).config == {"width": 8, "extra": 2}
    with pytest.raises(TypeError, match="named arguments only"):

        class Loose(RecordsArguments, nn.Module):
            def __init__(self, **kwargs) -> None:
                super().__init__()


@pytest.mark.parametrize("self_attention", [True, False])
def test_attend_is_the_multihead_attention_modules_own_forward(self_attention):
    """blocks.attend skips nn.MultiheadAttention's batch-first transposes, not its maths."""
    from globaldiff.models.blocks import attend

    torch.manual_seed(0)
    attention = nn.MultiheadAttention(32, 4, batch_first=True)
    query = torch.randn(3, 10, 32, requires_grad=True)
    memory = query if self_attention else torch.randn(3, 6, 32)
    ours = attend(attention, query, memory)
    theirs = attention(query, memory, memory, need_weights=False)[0]
    torch.testing.assert_close(ours, theirs)
    torch.testing.assert_close(
        torch.autograd.grad(ours.square().sum(), query)[0],
        torch.autograd.grad(theirs.square().sum(), query)[0],
    )
