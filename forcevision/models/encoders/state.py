"""Robot-state encoder: chosen fields of the kinematic state, optionally through an MLP.

With no hidden layers it passes the fields through unchanged (the staged standardiser scales them), so a
temporal head sees the raw tool-tip trajectory: the cleanest probe of what history adds to the force.
"""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

from forcevision.models.base import Encoder
from forcevision.models.weights import FreezableMixin, set_frozen
from forcevision.registry import ENCODERS

__all__ = ["StateEncoder"]


@ENCODERS.register("state")
class StateEncoder(FreezableMixin, Encoder):
    """``[N, S]`` state → its ``fields`` (column indices), then BatchNorm and ``hidden`` Linear+ReLU layers if
    any (without them the fields pass through and the staged standardiser scales them).

    ``names``: what those columns must hold (``meta.state_fields``, e.g. vx0, ax0); a run refuses a
    recording whose columns hold other fields, before training (runner/composition.py)."""

    input_key = "state"

    def __init__(
        self,
        fields: Sequence[int] = (0, 1, 2),
        hidden: Sequence[int] = (),
        freeze: bool = False,
        names: Sequence[str] | None = None,
    ) -> None:
        super().__init__()
        self.fields = [int(f) for f in fields]
        if not self.fields or min(self.fields) < 0:
            raise ValueError(f"state: 'fields' must be non-negative column indices, got {list(fields)}")
        self.names = None if names is None else [str(n) for n in names]
        if self.names is not None and len(self.names) != len(self.fields):
            raise ValueError(
                f"state: 'names' {self.names} must name each of the fields {self.fields}, one name each"
            )
        d = len(self.fields)
        # an MLP gets its input standardised by BatchNorm (raw states sit far from 0 in their units)
        layers: list[nn.Module] = [nn.BatchNorm1d(d, eps=1e-10)] if hidden else []  # metres: var ~1e-4
        for h in hidden:
            if int(h) <= 0:
                raise ValueError(f"state: 'hidden' sizes must be > 0, got {list(hidden)}")
            layers += [nn.Linear(d, int(h)), nn.ReLU(inplace=True)]
            d = int(h)
        self.mlp = nn.Sequential(*layers)
        self.out_dim = d
        set_frozen(self, freeze)

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 2 or x.shape[1] <= max(self.fields):
            raise ValueError(
                f"state: expected state [N, S] with S > {max(self.fields)} (fields {self.fields}), "
                f"got shape {tuple(x.shape)}"
            )
        return self.mlp(x[:, self.fields].float())
