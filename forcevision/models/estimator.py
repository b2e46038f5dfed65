"""ForceEstimator: routes batch keys to encoders by their ``input_key``, fuses, applies the temporal head.

Built only from component configs, so a checkpoint's hyper-parameters rebuild it with no code named
in them. All dimensions are derived: encoders declare ``out_dim``, the fusion op receives them and
declares its own, the head receives that.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor, nn

from forcevision.models.base import MODALITIES, Encoder, Fusion, TemporalHead
from forcevision.registry import ENCODERS, FUSIONS, TEMPORAL_HEADS


class FeatureStandardiser(nn.Module):
    """Per-dimension (x − mean) / std with statistics stored as buffers (saved in checkpoints)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def set_statistics(self, mean: Tensor, std: Tensor) -> None:
        """Use these statistics (std clamped away from zero)."""
        self.mean.copy_(mean.to(self.mean))
        self.std.copy_(std.to(self.std).clamp_min(1e-6))

    def forward(self, x: Tensor) -> Tensor:
        return (x - self.mean) / self.std


def _seeded(seed: int | None, slot: str, build: Any) -> Any:
    """Build a component from its own RNG stream derived from (seed, slot), leaving the global RNG as it was.

    So an encoder gets the same initial weights in every composition that uses it (a fair ablation,
    and shared feature caches), whatever else is built before it.
    """
    if seed is None:
        return build()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(zlib.crc32(f"{seed}:{slot}".encode()))
        return build()


def _mean(outputs: list[Tensor]) -> Tensor:
    """The ensemble members' mean output (one member's output as it is)."""
    return outputs[0] if len(outputs) == 1 else torch.stack(outputs).mean(dim=0)


#: model.uncertainty: what a head gives besides the force, each from its own copy of the temporal head
UNCERTAINTY_OUTPUTS = {"none": (), "gaussian": ("log_scale",), "quantile": ("lower", "upper")}
#: model.target: the force axes predicted. The force head gives z (the recordings' ``force_axis``); ``xyz`` adds
#: one copy of the temporal head per tangential axis, named here (their outputs, normalised per axis)
TARGET_OUTPUTS = {"z": (), "xyz": ("force_x", "force_y")}


class ForceEstimator(nn.Module):
    """encoders → fusion → temporal head; predicts the (normalised) force of each window's target.

    ``target`` (``model.target``): ``z``, the force along the recordings' ``force_axis``; or ``xyz``, which adds
    one head of the same kind per tangential axis (``force_x``, ``force_y``), so the output width follows the
    target and no dimension is written twice. Each axis head shares the encoders and the fusion, not the head,
    so the z output, streaming and export stay as they are.

    ``uncertainty`` (``model.uncertainty``): ``none``; ``gaussian`` (a second head of the same kind gives
    log σ, trained with the Gaussian NLL around the force head's output); or ``quantile`` (two more heads
    give the ``quantiles`` levels, trained with the pinball loss). Every registered head works, plugins'
    too; the force head and its output stay as they are, so streaming and export are unchanged.

    ``members`` (``model.members``): a deep ensemble of that many (fusion, temporal head) pairs over the
    same encoders and standardisers, each with its own initial weights from the training seed's RNG stream.
    The force is the members' mean, so streaming and export see one model; training gives every member
    its own loss (:meth:`member_outputs`), so members stay independent rather than co-adapting. Members share
    the batches and the early-stopping epoch; what averaging them buys is measured in docs/results.md
    ("Deep ensembles").
    """

    def __init__(
        self,
        encoders: Mapping[str, Mapping[str, Any]],
        fusion: Mapping[str, Any],
        temporal: Mapping[str, Any],
        seed: int | None = None,
        uncertainty: str = "none",
        quantiles: tuple[float, float] | list[float] = (0.05, 0.95),
        target: str = "z",
        members: int = 1,
    ) -> None:
        super().__init__()
        if isinstance(members, bool) or not isinstance(members, int) or members < 1:
            raise ValueError(f"model.members: expected a positive integer, got {members!r}")
        if members > 1 and (uncertainty != "none" or target != "z"):
            raise ValueError(
                f"model.members={members}: an ensemble needs model.uncertainty=none and model.target=z "
                f"(got uncertainty={uncertainty}, target={target})"
            )
        if target not in TARGET_OUTPUTS:
            raise ValueError(f"model.target: unknown '{target}'; valid: {', '.join(TARGET_OUTPUTS)}")
        self.target = target
        if uncertainty not in UNCERTAINTY_OUTPUTS:
            raise ValueError(
                f"model.uncertainty: unknown '{uncertainty}'; valid: {', '.join(UNCERTAINTY_OUTPUTS)}"
            )
        low, high = (float(q) for q in quantiles)
        if not 0.0 < low < high < 1.0:
            raise ValueError(
                f"model.quantiles: expected two levels 0 < low < high < 1, got {list(quantiles)}"
            )
        self.uncertainty, self.quantiles = uncertainty, (low, high)
        if not encoders:
            raise ValueError("model.encoders: at least one encoder is needed")
        self.encoder_configs = {slot: dict(cfg) for slot, cfg in encoders.items()}
        self.encoders = nn.ModuleDict(
            {
                slot: _seeded(
                    seed, slot, lambda c=cfg, s=slot: ENCODERS.build(c, config_key=f"model.encoders.{s}")
                )
                for slot, cfg in encoders.items()
            }
        )
        for slot, enc in self.encoders.items():
            if getattr(enc, "input_key", None) not in MODALITIES:
                raise ValueError(
                    f"model.encoders.{slot}: encoder '{getattr(enc, 'component_name', slot)}' declares "
                    f"input_key {getattr(enc, 'input_key', None)!r}; expected one of {MODALITIES}"
                )
        in_dims = {slot: int(enc.out_dim) for slot, enc in self.encoders.items()}
        self.fusion: Fusion = FUSIONS.build(fusion, config_key="model.fusion", in_dims=in_dims)
        self.temporal: TemporalHead = TEMPORAL_HEADS.build(
            temporal, config_key="model.temporal", in_dim=int(self.fusion.out_dim)
        )
        # members 2…K: built after the first from the same (training-seeded) RNG stream, so each starts elsewhere
        self.more_members = nn.ModuleList(
            nn.ModuleDict(
                {
                    "fusion": FUSIONS.build(fusion, config_key="model.fusion", in_dims=in_dims),
                    "temporal": TEMPORAL_HEADS.build(
                        temporal, config_key="model.temporal", in_dim=int(self.fusion.out_dim)
                    ),
                }
            )
            for _ in range(members - 1)
        )
        self.standardisers = nn.ModuleDict({slot: FeatureStandardiser(d) for slot, d in in_dims.items()})
        self.uncertainty_heads = self._head_copies(temporal, UNCERTAINTY_OUTPUTS[uncertainty], seed)
        self.axis_heads = self._head_copies(temporal, TARGET_OUTPUTS[target], seed)

    def _head_copies(
        self, temporal: Mapping[str, Any], names: tuple[str, ...], seed: int | None
    ) -> nn.ModuleDict:
        """One more temporal head of the configured kind per name (each from its own seeded RNG stream)."""
        in_dim = int(self.fusion.out_dim)
        return nn.ModuleDict(
            {
                name: _seeded(
                    seed,
                    f"temporal:{name}",
                    lambda: TEMPORAL_HEADS.build(temporal, config_key="model.temporal", in_dim=in_dim),
                )
                for name in names
            }
        )

    # -- what the data layer must deliver -----------------------------------------------------
    @property
    def input_keys(self) -> set[str]:
        """Modalities the encoders consume (e.g. ``{"rgb", "points"}``)."""
        return {enc.input_key for enc in self.encoders.values()}

    @property
    def points_displacement(self) -> bool:
        """Whether a points encoder reads a displacement channel (then the clouds carry one)."""
        return any(
            bool(getattr(enc, "displacement", False))
            for enc in self.encoders.values()
            if enc.input_key == "points"
        )

    @property
    def lookbehind(self) -> int:
        """Past frames the head's window needs."""
        return int(self.temporal.lookbehind)

    @property
    def lookahead(self) -> int:
        """Future frames the head's window needs (7 for the paper's centred 15-frame window)."""
        return int(self.temporal.lookahead)

    @property
    def out_dims(self) -> dict[str, int]:
        """Feature width per encoder slot."""
        return {slot: int(enc.out_dim) for slot, enc in self.encoders.items()}

    def encoder_slots(self) -> dict[str, Encoder]:
        """Encoders by slot name."""
        return dict(self.encoders.items())

    # -- forward ------------------------------------------------------------------------------
    def encode_frames(self, slot: str, frames: Tensor) -> Tensor:
        """Encode N frames of one slot's modality: ``[N, ...] → [N, D]``."""
        return self.encoders[slot](frames)

    def encode(self, batch: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Encode windows of raw frames: each ``batch[input_key]`` is ``[B, T, ...]`` → ``{slot: [B, T, D]}``."""
        out = {}
        for slot, enc in self.encoders.items():
            x = batch[enc.input_key]
            b, t = x.shape[:2]
            out[slot] = enc(x.reshape(b * t, *x.shape[2:])).reshape(b, t, -1)
        return out

    @property
    def members(self) -> int:
        """How many (fusion, temporal head) pairs the ensemble has (1: a plain model)."""
        return 1 + len(self.more_members)

    def member_pairs(self) -> list[tuple[Fusion, TemporalHead]]:
        """(fusion, temporal head) of every ensemble member; one pair for ``members=1``."""
        return [(self.fusion, self.temporal)] + [(m["fusion"], m["temporal"]) for m in self.more_members]

    def _standardised(self, features: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Raw features ``{slot: [B, T, D]}`` in the standardisers' units (training-frame statistics)."""
        return {slot: self.standardisers[slot](features[slot].float()) for slot in self.encoders}

    def member_outputs(self, batch: Mapping[str, Tensor]) -> Tensor:
        """Every member's normalised force per window, ``[B, members]`` (raw frames or cached ``features``)."""
        normed = self._standardised(batch["features"] if "features" in batch else self.encode(batch))
        return torch.stack([head(fusion(normed)) for fusion, head in self.member_pairs()], dim=-1)

    def head(self, features: Mapping[str, Tensor]) -> Tensor:
        """Standardise, fuse and apply the temporal head (the members' mean): ``{slot: [B, T, D]} → [B]``."""
        if not self.more_members:
            return self.temporal(self.fusion(self._standardised(features)))
        return self.member_outputs({"features": features}).mean(dim=-1)

    def head_outputs(self, features: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Like :meth:`head`, plus each uncertainty and axis head's output: ``{"force": [B], "log_scale": [B],
        "force_x": [B], …}`` (normalised units), the fusion computed once."""
        if self.more_members:  # an ensemble has no extra heads (checked when built)
            return {"force": self.head(features)}
        fused = self.fusion(self._standardised(features))
        extra = {**self.uncertainty_heads, **self.axis_heads}
        return {"force": self.temporal(fused), **{k: h(fused) for k, h in extra.items()}}

    def outputs(self, batch: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Raw frames (or cached ``features``) → :meth:`head_outputs` per window."""
        return self.head_outputs(batch["features"] if "features" in batch else self.encode(batch))

    def encode_real_frames(self, batch: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Encode clips ``[B, L, ...]``, passing only real frames (``batch["frame_valid"]``) through the encoders.

        Padding frames (repeats that make clips of one batch equally long) never reach an encoder, so they
        never enter its BatchNorm statistics; their features are zeros, and no real centre's window reads them.
        """
        real = batch.get("frame_valid")
        if real is None:
            return self.encode(batch)
        flat_real = real.reshape(-1)
        out = {}
        for slot, enc in self.encoders.items():
            x = batch[enc.input_key]
            b, t = x.shape[:2]
            feats = enc(x.reshape(b * t, *x.shape[2:])[flat_real])
            full = feats.new_zeros(b * t, feats.shape[-1])
            full[flat_real] = feats
            out[slot] = full.reshape(b, t, -1)
        return out

    def forward_clip(self, batch: Mapping[str, Tensor]) -> Tensor:
        """Clips of raw frames ``[B, L, ...]`` → force of every centre ``[B, L − receptive_field + 1]``.

        Each frame is encoded once; the head's ``forward_clip`` (or, for heads without one, the head on
        every window of the clip) predicts all centres.
        """
        features = self._standardised(self.encode_real_frames(batch))
        return _mean([self._clip_head(fusion(features), head, batch) for fusion, head in self.member_pairs()])

    def _clip_head(self, fused: Tensor, head: TemporalHead, batch: Mapping[str, Tensor]) -> Tensor:
        """One member's head over every centre of fused clips ``[B, L, D]`` (real centres only with ``valid``)."""
        clip = getattr(head, "forward_clip", None)
        if callable(clip) and "valid" not in batch:
            return clip(fused)
        b, length, d = fused.shape
        w = int(self.temporal.receptive_field)
        windows = fused.unfold(1, w, 1).permute(0, 1, 3, 2).reshape(b, length - w + 1, w, d)
        if "valid" not in batch:
            return head(windows.reshape(-1, w, d)).reshape(b, length - w + 1)
        # only the real centres' windows reach the head, so padding never enters its BatchNorm statistics
        valid = batch["valid"]
        out = fused.new_zeros(valid.shape)
        out[valid] = head(windows[valid]).to(out.dtype)
        return out

    def forward_sequence(self, features: Mapping[str, Tensor]) -> Tensor:
        """Raw features ``{slot: [B, L, D]}`` → normalised force of every target ``[B, L − rf + 1]``.

        Standardise, fuse, then the head's ``forward_sequence`` (one pass over the sequence where the head
        has one), else the head on every window of the sequence. ``rf`` is the head's receptive field;
        column ``j`` is frame ``j + lookbehind``. For offline prediction over whole recordings, where
        per-window heads repeat most of their work.
        """
        missing = sorted(set(self.encoders) - set(features))
        if missing:
            raise ValueError(
                f"forward_sequence: no features for encoder slot(s) {missing}; give {{slot: [B, L, D]}} "
                f"for every slot of model.encoders ({sorted(self.encoders)})"
            )
        normed = self._standardised(features)
        w = int(self.temporal.receptive_field)
        length = next(iter(normed.values())).shape[1]
        if length < w:
            raise ValueError(
                f"forward_sequence: a sequence needs at least {w} frames (the head's receptive field), "
                f"got {length}"
            )
        return _mean([self._head_sequence(head, fusion(normed)) for fusion, head in self.member_pairs()])

    def _fused_sequence(self, features: Mapping[str, Tensor]) -> Tensor:
        """Standardise and fuse raw features ``{slot: [B, L, D]}`` → ``[B, L, fusion.out_dim]``."""
        return self.fusion(self._standardised(features))

    def _head_sequence(self, head: nn.Module, fused: Tensor) -> Tensor:
        """One head over every window of fused sequences ``[B, L, D]`` → ``[B, L − rf + 1]``: its own
        ``forward_sequence`` (one pass) where it has one, else the head on each window."""
        sequence = getattr(head, "forward_sequence", None)
        if callable(sequence):
            return sequence(fused)
        b, length, d = fused.shape
        w = int(self.temporal.receptive_field)
        windows = fused.unfold(1, w, 1).permute(0, 1, 3, 2).reshape(b * (length - w + 1), w, d)
        return head(windows).reshape(b, length - w + 1)

    def uncertainty_sequence(self, features: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Raw features ``{slot: [B, L, D]}`` → each uncertainty head's normalised output for every target
        ``[B, L − rf + 1]`` (columns as :meth:`forward_sequence`); {} for ``uncertainty=none``."""
        return self._extra_sequence(self.uncertainty_heads, features)

    def axis_sequence(self, features: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Raw features ``{slot: [B, L, D]}`` → each axis head's normalised output (``force_x``, ``force_y``) for
        every target ``[B, L − rf + 1]`` (columns as :meth:`forward_sequence`); {} for ``target=z``."""
        return self._extra_sequence(self.axis_heads, features)

    def _extra_sequence(self, heads: nn.ModuleDict, features: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """The given extra heads over every window of the sequences, one fusion pass for all of them."""
        if not heads:
            return {}
        fused = self._fused_sequence(features)
        return {k: self._head_sequence(h, fused) for k, h in heads.items()}

    def forward(self, batch: Mapping[str, Tensor]) -> Tensor:
        """Raw frames (or cached ``features``) → normalised force per window."""
        if "features" in batch:
            return self.head(batch["features"])
        return self.head(self.encode(batch))

    def extra_loss(self) -> Tensor | float:
        """Regularisers components ask for (e.g. PointNet's feature-transform orthogonality)."""
        total: Tensor | float = 0.0
        for enc in self.encoders.values():
            reg = getattr(enc, "regularisation_loss", None)
            if callable(reg) and any(p.requires_grad for p in enc.parameters()):
                total = total + reg()
        return total
