"""VGG16 RGB encoder (ReLU(fc6) as in Gao et al. 2018, or fc7 / pooled conv features)."""

from __future__ import annotations

import torch
import torchvision
from torch import Tensor, nn

from forcevision.models.base import Encoder
from forcevision.models.weights import FreezableMixin, ImageInput, load_pretrained, set_frozen
from forcevision.registry import ENCODERS

__all__ = ["VGG16Encoder"]

FEATURES = {"fc6": 4096, "fc7": 4096, "pool": 512}


@ENCODERS.register("vgg16")
class VGG16Encoder(FreezableMixin, Encoder):
    """torchvision VGG16 cut at ``feature``.

    ``fc6`` keeps the classifier's first two modules (Linear, ReLU) like the reference code; ``fc7``
    keeps five (fc6, ReLU, Dropout, fc7, ReLU); ``pool`` global-average-pools the last conv block.
    Submodule names follow torchvision's, so the encoder's state dict is a subset of ``vgg16``'s.
    ``weights_path`` is a full torchvision ``vgg16`` state dict.
    """

    input_key = "rgb"

    def __init__(
        self,
        feature: str = "fc6",
        pretrained: bool | str = "auto",
        weights_path: str | None = None,
        freeze: bool = True,
        input_format: str = "imagenet",
        channels_last: bool = True,
    ) -> None:
        super().__init__()
        if feature not in FEATURES:
            raise ValueError(f"vgg16: feature must be one of {sorted(FEATURES)}, got {feature!r}")
        self.feature = feature
        self.out_dim = FEATURES[feature]
        self.input = ImageInput(input_format, channels_last, encoder="vgg16")
        net = torchvision.models.vgg16(weights=None)
        self.pretrained_loaded = load_pretrained(
            net,
            encoder="vgg16",
            weights_enum=torchvision.models.VGG16_Weights,
            pretrained=pretrained,
            weights_path=weights_path,
        )
        self.features = net.features
        if feature == "pool":
            self.avgpool = nn.AdaptiveAvgPool2d(1)
            self.classifier = nn.Identity()
        else:
            self.avgpool = net.avgpool  # adaptive 7×7: any input size reaches fc6 (224×224 is native)
            self.classifier = net.classifier[: 2 if feature == "fc6" else 5]
        if channels_last:
            self.features.to(memory_format=torch.channels_last)
        set_frozen(self, freeze)

    def forward(self, x: Tensor) -> Tensor:
        x = self.avgpool(self.features(self.input(x)))
        return self.classifier(torch.flatten(x, 1))
