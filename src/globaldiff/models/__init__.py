"""Networks as plain ``nn.Module``s: the generator, the face branch, the motion VAE."""

from .blocks import AdaLNBlock, Normalizer, sinusoidal_encoding
from .face import FaceTransformer
from .generator import GeneratorCondition, TwoStreamFlowNet, body_hand_merge, body_hand_split
from .official import OfficialPartsNet

# The generator networks a GlobalDiffModule can hold, by the name its checkpoints record
# (``network_architecture``): the project's two-stream network, and the authors' (``model=official``).
GENERATOR_NETWORKS = {"two_stream": TwoStreamFlowNet, "official": OfficialPartsNet}


def generator_architecture(network) -> str:
    """The :data:`GENERATOR_NETWORKS` name of ``network``'s class."""
    for name, cls in GENERATOR_NETWORKS.items():
        if type(network) is cls:
            return name
    raise TypeError(
        f"{type(network).__name__} is not a known generator network: add it to "
        "globaldiff.models.GENERATOR_NETWORKS so that its checkpoints can rebuild it"
    )


__all__ = [
    "GENERATOR_NETWORKS",
    "AdaLNBlock",
    "FaceTransformer",
    "GeneratorCondition",
    "Normalizer",
    "OfficialPartsNet",
    "TwoStreamFlowNet",
    "body_hand_merge",
    "body_hand_split",
    "generator_architecture",
    "sinusoidal_encoding",
]
