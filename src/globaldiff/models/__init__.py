"""Networks as plain ``nn.Module``s: the generator, the face branch, the motion VAE."""

from .blocks import AdaLNBlock, Normalizer, sinusoidal_encoding
from .face import FaceTransformer
from .generator import GeneratorCondition, TwoStreamFlowNet, body_hand_merge, body_hand_split
from .official import OfficialFaceModel, OfficialPartsNet

# The generator networks a GlobalDiffModule can hold, by the name its checkpoints record
# (``network_architecture``): the project's two-stream network, and the authors' (``model=official``).
GENERATOR_NETWORKS = {"two_stream": TwoStreamFlowNet, "official": OfficialPartsNet}
# Its face models, by the name its checkpoints record (``face_architecture``): the project's
# jointly trained branch, and the authors' frozen one (``model/face=official``).
FACE_MODELS = {"transformer": FaceTransformer, "official": OfficialFaceModel}


def _registered_name(module, registry: dict[str, type], registry_name: str, what: str) -> str:
    for name, cls in registry.items():
        if type(module) is cls:
            return name
    raise TypeError(
        f"{type(module).__name__} is not a known {what}: add it to "
        f"globaldiff.models.{registry_name} so that its checkpoints can rebuild it"
    )


def generator_architecture(network) -> str:
    """The :data:`GENERATOR_NETWORKS` name of ``network``'s class."""
    return _registered_name(network, GENERATOR_NETWORKS, "GENERATOR_NETWORKS", "generator network")


def face_architecture(face) -> str:
    """The :data:`FACE_MODELS` name of ``face``'s class."""
    return _registered_name(face, FACE_MODELS, "FACE_MODELS", "face model")


__all__ = [
    "FACE_MODELS",
    "GENERATOR_NETWORKS",
    "AdaLNBlock",
    "FaceTransformer",
    "GeneratorCondition",
    "Normalizer",
    "OfficialPartsNet",
    "TwoStreamFlowNet",
    "body_hand_merge",
    "body_hand_split",
    "face_architecture",
    "generator_architecture",
    "sinusoidal_encoding",
]
