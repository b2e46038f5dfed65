"""PointNet point-cloud encoder (Qi et al. 2017 classification backbone, as used by Gao et al. 2018)."""

from __future__ import annotations

import itertools

import torch
from torch import Tensor, nn

from forcevision.models.base import Encoder
from forcevision.models.weights import FreezableMixin, load_pretrained, set_frozen
from forcevision.registry import ENCODERS

__all__ = ["PointNetEncoder", "TNet"]


def _shared_mlp(sizes: list[int]) -> nn.Sequential:
    """Per-point 1×1 convolutions with BatchNorm and ReLU."""
    layers: list[nn.Module] = []
    for cin, cout in itertools.pairwise(sizes):
        layers += [nn.Conv1d(cin, cout, 1), nn.BatchNorm1d(cout), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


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

    def regularisation_loss(self) -> Tensor:
        """``mean_N ||I − A Aᵀ||²_F`` of the last feature transform; 0 without transforms / forward."""
        a = self.last_feature_transform
        if a is None:
            return torch.zeros((), device=next(self.parameters()).device)
        eye = torch.eye(a.shape[-1], device=a.device, dtype=a.dtype)
        return (eye - a @ a.transpose(1, 2)).pow(2).sum(dim=(1, 2)).mean()
