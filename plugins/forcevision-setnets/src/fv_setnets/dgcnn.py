"""DGCNN point-cloud encoder (Wang et al. 2019): EdgeConv layers over k-nearest-neighbour graphs.

PointNet treats every point alone until the global max-pool; EdgeConv looks at each point's local
neighbourhood (``h(x_i, x_j − x_i)``, max over the k neighbours), which is what a dimple pressed into
tissue is. A small configuration (k = 10, three EdgeConv layers, at most 1024 points) keeps it cheap on a CPU.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from forcevision.models.base import Encoder
from forcevision.models.weights import FreezableMixin, load_pretrained, set_frozen
from forcevision.registry import ENCODERS

__all__ = ["DGCNNEncoder", "EdgeConv", "knn", "neighbour_features"]


def knn(x: Tensor, k: int) -> Tensor:
    """Indices ``[N, P, k]`` of each point's k nearest points in ``x [N, P, C]`` (itself included)."""
    dist = torch.cdist(x, x)  # [N, P, P]
    return dist.topk(k, dim=-1, largest=False).indices


def neighbour_features(x: Tensor, idx: Tensor) -> Tensor:
    """Edge features ``[N, 2C, P, k]``: ``(x_i, x_j − x_i)`` for each point i and neighbour j = ``idx[i]``."""
    n, p, c = x.shape
    k = idx.shape[-1]
    batch = torch.arange(n, device=x.device).view(n, 1, 1)
    neighbours = x[batch, idx]  # [N, P, k, C]
    centre = x.unsqueeze(2).expand(n, p, k, c)
    return torch.cat([centre, neighbours - centre], dim=-1).permute(0, 3, 1, 2)


class EdgeConv(nn.Module):
    """One EdgeConv layer: a 1×1 conv over edge features, BatchNorm, LeakyReLU, max over the neighbours."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Conv2d(2 * c_in, c_out, 1, bias=False), nn.BatchNorm2d(c_out), nn.LeakyReLU(0.2)
        )

    def forward(self, x: Tensor, idx: Tensor) -> Tensor:
        """``x [N, P, C_in]`` and neighbour indices ``[N, P, k]`` → ``[N, P, C_out]``."""
        return self.mlp(neighbour_features(x, idx)).amax(dim=-1).transpose(1, 2)


@ENCODERS.register("dgcnn")
class DGCNNEncoder(FreezableMixin, Encoder):
    """``[N, P, 3]`` points (``[N, P, 4]`` with ``displacement``) → ``[N, out_dim]``.

    EdgeConv layers of ``channels`` widths; the first graph is over x, y, z, later ones over the previous
    layer's features when ``dynamic`` (the "dynamic graph" of DGCNN), else the first graph is reused. The
    layers' outputs are concatenated, lifted to ``emb_dim`` by a shared 1×1 conv, max- and mean-pooled over
    the points, and projected linearly to ``out_dim``. Clouds with more than ``max_points`` points are
    strided down to at most that many first (the kNN costs P² per frame). ``freeze`` and ``weights_path``
    behave as pointnet's.
    """

    input_key = "points"

    def __init__(
        self,
        out_dim: int = 256,
        k: int = 10,
        channels: Sequence[int] = (64, 64, 128),
        emb_dim: int = 256,
        dynamic: bool = True,
        max_points: int = 1024,
        displacement: bool = False,
        freeze: bool = False,
        weights_path: str | None = None,
    ) -> None:
        super().__init__()
        name = "dgcnn"
        for key, value in (("out_dim", out_dim), ("k", k), ("emb_dim", emb_dim), ("max_points", max_points)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: '{key}' must be a positive integer, got {value!r}")
        channels = list(channels)
        if not channels or any(isinstance(c, bool) or not isinstance(c, int) or c < 1 for c in channels):
            raise ValueError(
                f"{name}: 'channels' must be a non-empty list of positive integers, got {channels}"
            )
        if k > max_points:
            raise ValueError(f"{name}: k={k} neighbours cannot exceed max_points={max_points}")
        self.out_dim = out_dim
        self.k = k
        self.dynamic = bool(dynamic)
        self.max_points = max_points
        #: a 4th point channel (displacement along the view ray); the data module reads it from here
        self.displacement = bool(displacement)
        self.in_channels = 4 if self.displacement else 3
        widths = [self.in_channels, *channels]
        self.edge_convs = nn.ModuleList(EdgeConv(a, b) for a, b in zip(widths[:-1], widths[1:], strict=True))
        self.embed = nn.Sequential(
            nn.Conv1d(sum(channels), emb_dim, 1, bias=False), nn.BatchNorm1d(emb_dim), nn.LeakyReLU(0.2)
        )
        self.fc = nn.Linear(2 * emb_dim, out_dim)
        self.pretrained_loaded = load_pretrained(
            self, encoder=name, weights_enum=None, pretrained=False, weights_path=weights_path
        )
        set_frozen(self, freeze)

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 3 or x.shape[-1] != self.in_channels:
            raise ValueError(
                f"dgcnn: expected points [N, P, {self.in_channels}]"
                f"{' (x, y, z, displacement)' if self.displacement else ''}, got shape {tuple(x.shape)}"
            )
        x = x.float()
        if x.shape[1] > self.max_points:
            stride = -(-x.shape[1] // self.max_points)  # ceil: at most max_points remain
            x = x[:, ::stride]
        if x.shape[1] < self.k:
            raise ValueError(f"dgcnn: a cloud of {x.shape[1]} points has fewer than k={self.k} neighbours")
        idx = knn(x[..., :3], self.k)
        h, outs = x, []
        for i, conv in enumerate(self.edge_convs):
            if self.dynamic and i > 0:
                idx = knn(h, self.k)
            h = conv(h, idx)
            outs.append(h)
        e = self.embed(torch.cat(outs, dim=-1).transpose(1, 2))  # [N, emb, P]
        return self.fc(torch.cat([e.amax(dim=-1), e.mean(dim=-1)], dim=-1))
