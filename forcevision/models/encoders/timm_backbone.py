"""timm backbones as RGB encoders, with the preprocessing of timm's pretrained data config.

``timm`` is imported lazily (on the first build), so discovery and data-loader workers stay quick.
Their weights (``pretrained``) are found and loaded by :mod:`forcevision.models.encoders.timm_weights`.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from forcevision.models.base import Encoder
from forcevision.models.encoders.timm_weights import (
    LITE_WHEELS,
    create_backbone,
    encoder_label,
    lite_weights_file,
    load_lite_state_dict,
    map_state_dict,
    timm_cached_file,
)
from forcevision.models.weights import FreezableMixin, set_frozen
from forcevision.registry import ENCODERS

__all__ = [
    "LITE_WHEELS",
    "EfficientNetLite0Encoder",
    "EfficientNetLite1Encoder",
    "EfficientNetLite2Encoder",
    "TimmEncoder",
    "TimmInput",
    "create_backbone",
    "lite_weights_file",
    "load_lite_state_dict",
    "map_state_dict",
    "timm_cached_file",
]

_RESIZE_MODES = {"bilinear", "bicubic"}  # the ones F.interpolate can antialias
#: what the image slot can read: the frame itself, or the frame beside its recording's rest image
IMAGE_INPUTS = ("rgb", "rgb_change")


# -- preprocessing -------------------------------------------------------------------------------
class TimmInput(nn.Module):
    """uint8 RGB ``[N, 3, H, W]`` → the float input a timm model's pretrained data config asks for.

    Scales to [0, 1], resizes the whole frame (no crop: a tool at the image border must stay in
    view) to ``size`` with antialiasing if it differs, then normalises with ``mean`` / ``std``.
    With ``change``, the input is ``rgb_change`` (``[N, 6, H, W]``: the frame, then the rest image) and
    the image handed on is mid-grey plus their difference, clipped to [0, 1]: what did not change is grey.
    """

    def __init__(
        self,
        mean: tuple[float, ...],
        std: tuple[float, ...],
        size: tuple[int, int],
        interpolation: str = "bilinear",
        channels_last: bool = True,
        change: bool = False,
    ) -> None:
        super().__init__()
        self.change = bool(change)
        self.size = (int(size[0]), int(size[1]))
        self.interpolation = interpolation if interpolation in _RESIZE_MODES else "bilinear"
        self.channels_last = channels_last
        self.register_buffer(
            "mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1), persistent=False
        )
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1), persistent=False)

    @classmethod
    def from_model(
        cls, model: nn.Module, input_size: int | None = None, channels_last: bool = True, change: bool = False
    ) -> TimmInput:
        """The preprocessing of ``model``'s timm data config (``input_size`` overrides the size)."""
        import timm.data

        cfg = timm.data.resolve_model_data_config(model)
        size = (input_size, input_size) if input_size else tuple(cfg["input_size"][-2:])
        return cls(
            tuple(cfg["mean"]),
            tuple(cfg["std"]),
            size,
            str(cfg.get("interpolation", "bilinear")),
            channels_last,
            change,
        )

    @property
    def spec(self) -> dict[str, Any]:
        """What the preprocessing does, as plain values (for cache keys and metrics)."""
        change = {"input": "0.5 + (frame − rest image), clipped"} if self.change else {}
        return {
            **change,
            "size": list(self.size),
            "mean": [round(float(v), 6) for v in self.mean.flatten()],
            "std": [round(float(v), 6) for v in self.std.flatten()],
            "interpolation": self.interpolation,
            "resize": "whole frame, antialiased",
        }

    def forward(self, x: Tensor) -> Tensor:
        channels = 6 if self.change else 3
        if x.ndim != 4 or x.shape[1] != channels:
            what = (
                "frame and rest image [N, 6, H, W] (rgb_change)" if self.change else "RGB images [N, 3, H, W]"
            )
            raise ValueError(f"expected {what}, got shape {tuple(x.shape)}")
        if self.change:
            x = ((x[:, :3].float() - x[:, 3:].float()) / 255.0 + 0.5).clamp(0.0, 1.0)
        else:
            x = x.float() / 255.0  # 0–255 values (uint8 as delivered), as ImageInput expects too
        if tuple(x.shape[-2:]) != self.size:
            x = F.interpolate(x, size=self.size, mode=self.interpolation, antialias=True, align_corners=False)
        x = (x - self.mean) / self.std
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return x


# -- the encoder ---------------------------------------------------------------------------------
@ENCODERS.register("timm")
class TimmEncoder(FreezableMixin, Encoder):
    """Any timm model as a per-frame RGB encoder: its pooled pre-logits features (``out_dim`` measured).

    ``feature_stage`` takes instead the feature map of that ``feature_info`` stage (what
    ``features_only`` returns; negative counts from the end), pooled by ``pool``; the later layers
    are pruned. ``input_size`` overrides the square input size of the pretrained data config.
    ``input: rgb_change`` reads each frame beside the recording's rest image (the per-pixel median of its
    training frames) and encodes their difference (TimmInput), so the features follow what changed
    (a dimple's shading, the instruments) and not the specimen's texture at one place or another.
    """

    input_key = "rgb"

    def __init__(
        self,
        arch: str = "tf_efficientnet_lite0",
        pretrained: bool | str = "auto",
        freeze: bool = True,
        pool: str = "avg",
        feature_stage: int | None = None,
        input_size: int | None = None,
        channels_last: bool = True,
        input: str = "rgb",
    ) -> None:
        super().__init__()
        if input not in IMAGE_INPUTS:
            raise ValueError(
                f"{encoder_label(arch)}: input must be one of {', '.join(IMAGE_INPUTS)}, got {input!r}"
            )
        self.input_key = input
        if not pool:
            raise ValueError(
                f"{encoder_label(arch)}: pool must name a global pooling (e.g. avg, max, avgmax, catavgmax)"
            )
        if input_size is not None and int(input_size) < 8:
            raise ValueError(
                f"{encoder_label(arch)}: input_size must be a side length ≥ 8 pixels, got {input_size!r}"
            )
        from timm.layers import SelectAdaptivePool2d

        self.arch = arch
        net, source = create_backbone(arch, pretrained)
        self.pretrained_loaded = source is not None
        self.weights_source = source
        self.input = TimmInput.from_model(net, input_size, channels_last, change=input == "rgb_change")
        if hasattr(net, "drop_rate"):
            net.drop_rate = 0.0  # no dropout on the features themselves (a trainable head has its own)
        self.feature_stage: int | None = None
        self.pool: nn.Module | None = None
        if feature_stage is None:
            net.reset_classifier(0, global_pool=pool)
            self.out_dim = 0  # measured below: num_features, ×2 for catavgmax, head_hidden_size if any
        else:
            channels = [int(info["num_chs"]) for info in net.feature_info]
            stage = int(feature_stage)
            if not -len(channels) <= stage < len(channels):
                raise ValueError(
                    f"{encoder_label(arch)}: feature_stage must be in [{-len(channels)}, {len(channels) - 1}] "
                    f"(its feature_info stages have {channels} channels), got {feature_stage!r}"
                )
            stage %= len(channels)
            if not hasattr(net, "forward_intermediates"):
                raise ValueError(
                    f"{encoder_label(arch)}: this timm model has no forward_intermediates; unset feature_stage"
                )
            net.prune_intermediate_layers(indices=[stage], prune_head=True)
            self.feature_stage = stage
            self.pool = SelectAdaptivePool2d(pool_type=pool, flatten=True)
            self.out_dim = channels[stage] * int(self.pool.feat_mult())
        self.net = net
        if channels_last:
            self.net.to(memory_format=torch.channels_last)
        if self.feature_stage is None:
            probe = torch.zeros(1, 6 if self.input.change else 3, *self.input.size, dtype=torch.uint8)
            with torch.no_grad():  # one frame through the model: no attribute covers every timm head
                self.out_dim = int(self.net.eval()(self.input(probe)).shape[-1])
            self.net.train()
        self.input_spec = {"arch": arch, "feature_stage": self.feature_stage, "pool": pool, **self.input.spec}
        set_frozen(self, freeze)

    def forward(self, x: Tensor) -> Tensor:
        x = self.input(x)
        if self.feature_stage is None:
            return self.net(x)
        (fmap,) = self.net.forward_intermediates(x, indices=[self.feature_stage], intermediates_only=True)
        assert self.pool is not None
        return self.pool(fmap)


def _variant(arch: str, title: str) -> type[TimmEncoder]:
    """A subclass fixing ``arch`` whose ``__init__`` lists the real kwargs (the registry reads them)."""

    class Variant(TimmEncoder):
        def __init__(
            self,
            pretrained: bool | str = "auto",
            freeze: bool = True,
            pool: str = "avg",
            feature_stage: int | None = None,
            input_size: int | None = None,
            channels_last: bool = True,
            input: str = "rgb",
        ) -> None:
            super().__init__(
                arch,
                pretrained=pretrained,
                freeze=freeze,
                pool=pool,
                feature_stage=feature_stage,
                input_size=input_size,
                channels_last=channels_last,
                input=input,
            )

    Variant.__name__ = Variant.__qualname__ = f"{title}Encoder"
    Variant.__doc__ = (
        f"{title}: pooled 1280-d features of timm ``{arch}``, ImageNet weights from the "
        f"{LITE_WHEELS[arch]} wheel."
    )
    return Variant


EfficientNetLite0Encoder = ENCODERS.register("efficientnet_lite0")(
    _variant("tf_efficientnet_lite0", "EfficientNetLite0")
)
EfficientNetLite1Encoder = ENCODERS.register("efficientnet_lite1")(
    _variant("tf_efficientnet_lite1", "EfficientNetLite1")
)
EfficientNetLite2Encoder = ENCODERS.register("efficientnet_lite2")(
    _variant("tf_efficientnet_lite2", "EfficientNetLite2")
)
