"""ResNet-18/34/50 RGB encoders: global-average-pooled torchvision ResNet features (512/512/2048-d)."""

from __future__ import annotations

import torch
import torchvision
from torch import Tensor, nn

from forcevision.models.base import Encoder
from forcevision.models.weights import FreezableMixin, ImageInput, load_pretrained, set_frozen
from forcevision.registry import ENCODERS

__all__ = ["ResNet18Encoder", "ResNet34Encoder", "ResNet50Encoder", "ResNetEncoder"]

_VARIANTS = {
    18: (torchvision.models.resnet18, torchvision.models.ResNet18_Weights),
    34: (torchvision.models.resnet34, torchvision.models.ResNet34_Weights),
    50: (torchvision.models.resnet50, torchvision.models.ResNet50_Weights),
}


class ResNetEncoder(FreezableMixin, Encoder):
    """A torchvision ResNet of the given ``depth`` with its ``fc`` layer removed.

    ``weights_path`` is a full torchvision ``resnet<depth>`` state dict (``fc.*`` keys included).
    """

    input_key = "rgb"

    def __init__(
        self,
        depth: int,
        *,
        pretrained: bool | str = "auto",
        weights_path: str | None = None,
        freeze: bool = True,
        input_format: str = "imagenet",
        channels_last: bool = True,
    ) -> None:
        super().__init__()
        if depth not in _VARIANTS:
            raise ValueError(f"resnet: depth must be one of {sorted(_VARIANTS)}, got {depth!r}")
        name = f"resnet{depth}"
        build, weights_enum = _VARIANTS[depth]
        self.depth = depth
        self.input = ImageInput(input_format, channels_last, encoder=name)
        net = build(weights=None)
        self.pretrained_loaded = load_pretrained(
            net, encoder=name, weights_enum=weights_enum, pretrained=pretrained, weights_path=weights_path
        )
        self.out_dim = net.fc.in_features
        net.fc = nn.Identity()
        self.net = net
        if channels_last:
            self.net.to(memory_format=torch.channels_last)
        set_frozen(self, freeze)

    def forward(self, x: Tensor) -> Tensor:
        return self.net(self.input(x))


def _variant(depth: int) -> type[ResNetEncoder]:
    """A subclass fixing ``depth`` whose ``__init__`` lists the real kwargs (the registry reads them)."""

    class Variant(ResNetEncoder):
        def __init__(
            self,
            pretrained: bool | str = "auto",
            weights_path: str | None = None,
            freeze: bool = True,
            input_format: str = "imagenet",
            channels_last: bool = True,
        ) -> None:
            super().__init__(
                depth,
                pretrained=pretrained,
                weights_path=weights_path,
                freeze=freeze,
                input_format=input_format,
                channels_last=channels_last,
            )

    Variant.__name__ = Variant.__qualname__ = f"ResNet{depth}Encoder"
    Variant.__doc__ = f"ResNet-{depth} encoder: global-pooled features of torchvision ``resnet{depth}``."
    return Variant


ResNet18Encoder = ENCODERS.register("resnet18")(_variant(18))
ResNet34Encoder = ENCODERS.register("resnet34")(_variant(34))
ResNet50Encoder = ENCODERS.register("resnet50")(_variant(50))
