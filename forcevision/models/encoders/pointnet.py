"""PointNet point-cloud encoder (Qi et al. 2017 classification backbone, as used by Gao et al. 2018)."""

from __future__ import annotations

import copy
import itertools

import torch
from torch import Tensor, nn

from forcevision.models.base import Encoder
from forcevision.models.weights import FreezableMixin, load_pretrained, set_frozen
from forcevision.registry import ENCODERS

__all__ = ["LinearPointNet", "PointNetEncoder", "TNet", "folded_layers", "pointwise_max"]


def _shared_mlp(sizes: list[int]) -> nn.Sequential:
    """Per-point 1×1 convolutions with BatchNorm and ReLU."""
    layers: list[nn.Module] = []
    for cin, cout in itertools.pairwise(sizes):
        layers += [nn.Conv1d(cin, cout, 1), nn.BatchNorm1d(cout), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


def _inference_ready(mlp: nn.Sequential) -> bool:
    """True when every BatchNorm of a shared MLP uses its running statistics (eval mode)."""
    return not any(m.training for m in mlp if isinstance(m, nn.BatchNorm1d))


def folded_layers(mlp: nn.Sequential) -> list[tuple[Tensor, Tensor]]:
    """A shared MLP in eval mode as ``(W [C_in, C_out], b)`` per layer, BatchNorm folded into the 1×1 conv.

    Folded in float32 and cast back to the weights' dtype; differentiable (computed from the parameters
    on every call, so it never goes stale after an optimiser step or a ``load_state_dict``).
    """
    mods = list(mlp)
    layers = []
    for conv, bn in zip(mods[0::3], mods[1::3], strict=True):
        scale = bn.weight.float() * torch.rsqrt(bn.running_var.float() + bn.eps)
        weight = (conv.weight[:, :, 0].float() * scale[:, None]).t()
        bias = (conv.bias.float() - bn.running_mean.float()) * scale + bn.bias.float()
        layers.append((weight.to(conv.weight.dtype), bias.to(conv.weight.dtype)))
    return layers


def pointwise_max(h: Tensor, layers: list[tuple[Tensor, Tensor]], pool: bool) -> Tensor:
    """Folded shared MLP over points ``h [N, P, C]`` as one matmul per layer; with ``pool``, the max over
    the points ``[N, C_out]``, else ``[N, P, C_out]``.

    The last layer of a pooled MLP takes the max before its bias and ReLU (both are monotone per
    channel, so ``max_p ReLU(z_p + b) = ReLU(max_p z_p + b)``), saving two passes over ``[N, P, C_out]``.
    """
    n, p, _ = h.shape
    flat = h.reshape(n * p, -1)
    last = len(layers) - 1
    for i, (weight, bias) in enumerate(layers):
        if pool and i == last:
            return torch.relu((flat @ weight).view(n, p, -1).amax(dim=1) + bias)
        flat = torch.relu(torch.addmm(bias, flat, weight))
    return flat.view(n, p, -1)


class TNet(nn.Module):
    """Predicts a k×k transform from ``[N, k, P]`` features; starts as the identity.

    Shared MLP 64-128-1024, max-pool, FC 512-256-k², with no batch norm on the FC layers.
    """

    def __init__(self, k: int) -> None:
        super().__init__()
        self.k = k
        self.mlp = _shared_mlp([k, 64, 128, 1024])
        self.fc = nn.Sequential(
            nn.Linear(1024, 512), nn.ReLU(inplace=True), nn.Linear(512, 256), nn.ReLU(inplace=True)
        )
        self.out = nn.Linear(256, k * k)
        nn.init.zeros_(self.out.weight)
        with torch.no_grad():
            self.out.bias.copy_(torch.eye(k).flatten())

    def forward(self, x: Tensor) -> Tensor:
        g = self.mlp(x).amax(dim=2)
        return self.out(self.fc(g)).view(-1, self.k, self.k)

    def forward_points(self, h: Tensor) -> Tensor:
        """The same transform from points-last features ``[N, P, k]`` with BatchNorm folded (eval mode)."""
        g = pointwise_max(h, folded_layers(self.mlp), pool=True)
        return self.out(self.fc(g)).view(-1, self.k, self.k)


@ENCODERS.register("pointnet")
class PointNetEncoder(FreezableMixin, Encoder):
    """``[N, P, 3]`` points → ``[N, out_dim]``: the output of PointNet's first FC layer (+ReLU).

    Input T-Net (3×3) → shared MLP 64, 64 → feature T-Net (64×64) → shared MLP 64, 128, 1024 →
    max-pool → Linear(1024, out_dim) + ReLU, no batch norm on FC layers (reference code).
    ``transforms=False`` drops both T-Nets. No downloadable weights exist; ``weights_path`` loads a
    state dict of this module. :meth:`regularisation_loss` gives the feature-transform orthogonality
    term ``||I − AAᵀ||²_F`` (batch mean) of the last forward pass.
    """

    input_key = "points"

    def __init__(
        self,
        out_dim: int = 512,
        transforms: bool = True,
        freeze: bool = False,
        weights_path: str | None = None,
        displacement: bool = False,
    ) -> None:
        super().__init__()
        self.out_dim = int(out_dim)
        self.transforms = transforms
        #: a 4th point channel, the displacement along the view ray from the rest depth (tissue pushed in);
        #: the data module derives ``data.points.displacement`` from it
        self.displacement = bool(displacement)
        self.in_channels = 4 if self.displacement else 3
        self.input_tnet = TNet(3) if transforms else None
        self.mlp1 = _shared_mlp([self.in_channels, 64, 64])
        self.feature_tnet = TNet(64) if transforms else None
        self.mlp2 = _shared_mlp([64, 64, 128, 1024])
        self.fc = nn.Sequential(nn.Linear(1024, self.out_dim), nn.ReLU(inplace=True))
        self.last_feature_transform: Tensor | None = None
        self.pretrained_loaded = load_pretrained(
            self, encoder="pointnet", weights_enum=None, pretrained=False, weights_path=weights_path
        )
        set_frozen(self, freeze)

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 3 or x.shape[-1] != self.in_channels:
            raise ValueError(
                f"pointnet: expected points [N, P, {self.in_channels}]"
                f"{' (x, y, z, displacement)' if self.displacement else ''}, got shape {tuple(x.shape)}"
            )
        if self._inference_ready() and not torch.onnx.is_in_onnx_export():  # ORT fuses Conv+BN itself
            return self._forward_folded(x.float())
        x = x.float().transpose(1, 2)  # [N, C, P]
        if self.input_tnet is not None:  # the spatial transform acts on x, y, z only
            xyz = torch.bmm(self.input_tnet(x[:, :3]).transpose(1, 2), x[:, :3])  # points @ A
            x = torch.cat([xyz, x[:, 3:]], dim=1)
        x = self.mlp1(x)
        if self.feature_tnet is not None:
            a = self.feature_tnet(x)
            self.last_feature_transform = a
            x = torch.bmm(a.transpose(1, 2), x)
        return self.fc(self.mlp2(x).amax(dim=2))

    def _inference_ready(self) -> bool:
        """Every BatchNorm in eval mode: the folded matmul form computes the same function."""
        mlps = [self.mlp1, self.mlp2] + [t.mlp for t in (self.input_tnet, self.feature_tnet) if t is not None]
        return all(_inference_ready(m) for m in mlps)

    def _forward_folded(self, x: Tensor) -> Tensor:
        """Eval-mode forward on ``[N, P, C]`` points: BatchNorm folded into each 1×1 conv, which becomes one
        matmul over all points (2.8× faster than Conv1d + BatchNorm at batch 1 on a 2-core CPU, equal to
        ~1e-7); under autocast the matmuls run in its dtype as the convolutions did."""
        h = x
        if self.input_tnet is not None:  # the spatial transform acts on x, y, z only
            xyz = h[..., :3]
            h = torch.cat([torch.bmm(xyz, self.input_tnet.forward_points(xyz)), h[..., 3:]], dim=-1)
        h = pointwise_max(h, folded_layers(self.mlp1), pool=False)
        if self.feature_tnet is not None:
            a = self.feature_tnet.forward_points(h)
            self.last_feature_transform = a
            h = torch.bmm(h, a.to(h.dtype))
        return self.fc(pointwise_max(h, folded_layers(self.mlp2), pool=True))

    def linear_form(self) -> LinearPointNet:
        """This encoder in eval mode as :class:`LinearPointNet`: the same function, every 1×1 conv + BatchNorm
        an ``nn.Linear`` (what int8 quantisers annotate). A copy: later changes to this one do not reach it."""
        if not self._inference_ready():
            raise ValueError(
                "pointnet: linear_form needs eval mode (BatchNorm folded with its running statistics)"
            )
        return LinearPointNet(self).eval()

    def regularisation_loss(self) -> Tensor:
        """``mean_N ||I − A Aᵀ||²_F`` of the last feature transform; 0 without transforms / forward."""
        a = self.last_feature_transform
        if a is None:
            return torch.zeros((), device=next(self.parameters()).device)
        eye = torch.eye(a.shape[-1], device=a.device, dtype=a.dtype)
        return (eye - a @ a.transpose(1, 2)).pow(2).sum(dim=(1, 2)).mean()


def _linear_mlp(mlp: nn.Sequential) -> nn.ModuleList:
    """A shared MLP's folded layers (:func:`folded_layers`) as ``nn.Linear`` modules (copies)."""
    layers = nn.ModuleList()
    for weight, bias in folded_layers(mlp):
        linear = nn.Linear(weight.shape[0], weight.shape[1])
        with torch.no_grad():
            linear.weight.copy_(weight.t())
            linear.bias.copy_(bias)
        layers.append(linear)
    return layers


def _run_linear_mlp(layers: nn.ModuleList, h: Tensor, pool: bool) -> Tensor:
    for linear in layers:
        h = torch.relu(linear(h))
    return h.amax(dim=1) if pool else h


class _LinearTNet(nn.Module):
    """A :class:`TNet` with its shared MLP as ``nn.Linear`` layers (copies of its folded weights and FCs)."""

    def __init__(self, tnet: TNet) -> None:
        super().__init__()
        self.k = tnet.k
        self.mlp = _linear_mlp(tnet.mlp)
        self.fc = copy.deepcopy(nn.Sequential(*tnet.fc, tnet.out))

    def forward(self, h: Tensor) -> Tensor:
        return self.fc(_run_linear_mlp(self.mlp, h, pool=True)).view(-1, self.k, self.k)


class LinearPointNet(nn.Module):
    """A :class:`PointNetEncoder` in eval mode with each shared MLP as ``nn.Linear`` layers over ``[N, P, C]``
    points (BatchNorm folded): equal to the encoder's eval forward, in the form int8 quantisers (PT2E's
    X86InductorQuantizer) annotate, where the folded ``addmm`` form stays in float. Every weight is a copy, so
    quantising this one leaves the encoder as it was."""

    def __init__(self, encoder: PointNetEncoder) -> None:
        super().__init__()
        self.input_tnet = _LinearTNet(encoder.input_tnet) if encoder.input_tnet is not None else None
        self.mlp1 = _linear_mlp(encoder.mlp1)
        self.feature_tnet = _LinearTNet(encoder.feature_tnet) if encoder.feature_tnet is not None else None
        self.mlp2 = _linear_mlp(encoder.mlp2)
        self.fc = copy.deepcopy(encoder.fc)

    def forward(self, x: Tensor) -> Tensor:
        h = x.float()
        if self.input_tnet is not None:  # the spatial transform acts on x, y, z only
            xyz = h[..., :3]
            h = torch.cat([torch.bmm(xyz, self.input_tnet(xyz)), h[..., 3:]], dim=-1)
        h = _run_linear_mlp(self.mlp1, h, pool=False)
        if self.feature_tnet is not None:
            h = torch.bmm(h, self.feature_tnet(h))
        return self.fc(_run_linear_mlp(self.mlp2, h, pool=True))
