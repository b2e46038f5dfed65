"""Pretrained-weight loading (local file, torch hub cache, download) and freezing shared by encoders.

Offline machines are the normal case here, so a missing download never hangs or crashes a run that
asked for ``pretrained: auto``: it falls back to random initialisation with one loud warning that
says exactly where to put the weights. ``pretrained: true`` turns the same situation into an error.
"""

from __future__ import annotations

import contextlib
import contextvars
import logging
import os
import socket
import warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, Literal
from urllib.parse import urlparse

import torch
from torch import Tensor, nn

from forcevision.utils.safety import safe_load

__all__ = [
    "DOWNLOAD_TIMEOUT_ENV",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "OFFLINE_ENV",
    "FreezableMixin",
    "ImageInput",
    "IncompatibleWeightsError",
    "PretrainedWeightsUnavailable",
    "set_frozen",
    "hub_checkpoint_path",
    "rebuilding_from_checkpoint",
    "weights_from_checkpoint",
    "load_pretrained",
    "load_state_dict_file",
    "parse_pretrained",
    "reset_warnings",
]

log = logging.getLogger(__name__)

OFFLINE_ENV = "FORCEVISION_OFFLINE"
DOWNLOAD_TIMEOUT_ENV = "FORCEVISION_DOWNLOAD_TIMEOUT"
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

Pretrained = bool | Literal["auto"]

_warned: set[str] = set()  # encoder names that already warned about missing weights
#: set while a checkpoint's model is rebuilt: its state dict brings every weight, so none is fetched
_FROM_CHECKPOINT: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "forcevision_from_checkpoint", default=False
)


@contextlib.contextmanager
def weights_from_checkpoint() -> Iterator[None]:
    """Build encoders without loading pretrained weights or ``weights_path`` files: what rebuilding a
    checkpoint's model needs (its state dict follows). Nothing is downloaded, and a weights file of the
    training machine need not exist here."""
    token = _FROM_CHECKPOINT.set(True)
    try:
        yield
    finally:
        _FROM_CHECKPOINT.reset(token)


def rebuilding_from_checkpoint() -> bool:
    """True inside :func:`weights_from_checkpoint` (encoders must not load weights of their own)."""
    return _FROM_CHECKPOINT.get()


class PretrainedWeightsUnavailable(RuntimeError):
    """``pretrained=True`` but the weights are neither cached nor downloadable."""


class IncompatibleWeightsError(RuntimeError):
    """A state dict does not fit the model (missing / unexpected keys, wrong shapes)."""


def reset_warnings() -> None:
    """Forget which encoders already warned (for tests)."""
    _warned.clear()


def parse_pretrained(value: bool | str, *, encoder: str = "encoder") -> Pretrained:
    """Normalise ``True | False | "auto"`` (also the strings "true" / "false", any case)."""
    if isinstance(value, bool):
        return value
    if isinstance(value, str):
        text = value.strip().lower()
        if text in {"true", "false", "auto"}:
            return {"true": True, "false": False}.get(text, "auto")  # type: ignore[return-value]
    raise ValueError(f"{encoder}: pretrained must be true, false or 'auto', got {value!r}")


def hub_checkpoint_path(weights_enum: Any) -> Path:
    """Where torchvision caches (and looks for) the default weights of ``weights_enum``."""
    name = os.path.basename(urlparse(weights_enum.DEFAULT.url).path)
    return Path(torch.hub.get_dir()) / "checkpoints" / name


def _how_to(encoder: str, weights_enum: Any | None) -> str:
    msg = f"To supply them, set weights_path=<file> (a state-dict file) in the {encoder} encoder config"
    if weights_enum is not None:
        target = hub_checkpoint_path(weights_enum)
        msg += f", or place the torchvision file {target.name} in {target.parent}/"
        msg += f" (it is downloaded from {weights_enum.DEFAULT.url})"
    return msg + "."


def load_state_dict_file(path: str | os.PathLike[str], *, encoder: str = "encoder") -> dict[str, Tensor]:
    """Read a state dict from disk (plain, or wrapped under ``state_dict`` as Lightning saves it)."""
    file = Path(path).expanduser()
    if not file.is_file():
        raise FileNotFoundError(f"{encoder}: weights_path {str(file)!r} does not exist (or is not a file)")
    obj = safe_load(file, map_location="cpu", key=f"{encoder}: weights_path")  # weights_only, allowlist
    if isinstance(obj, Mapping) and isinstance(obj.get("state_dict"), Mapping):
        obj = obj["state_dict"]
    if not isinstance(obj, Mapping):
        raise IncompatibleWeightsError(f"{encoder}: {file} holds a {type(obj).__name__}, not a state dict")
    state = dict(obj)
    if state and all(k.startswith("module.") for k in state):  # saved from DataParallel
        state = {k[len("module.") :]: v for k, v in state.items()}
    return state


def _apply(model: nn.Module, state: dict[str, Tensor], *, encoder: str, source: str, strict: bool) -> None:
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [
        f"{k}: file {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
        for k in sorted(set(own) & set(state))
        if tuple(state[k].shape) != tuple(own[k].shape)
    ]

    def few(keys: list[str]) -> str:
        return ", ".join(keys[:5]) + (f", … ({len(keys)} in all)" if len(keys) > 5 else "")

    problems = []
    if strict and missing:
        problems.append(f"missing keys: {few(missing)}")
    if strict and unexpected:
        problems.append(f"unexpected keys: {few(unexpected)}")
    if shapes:
        problems.append(f"shape mismatches: {few(shapes)}")
    if problems:
        raise IncompatibleWeightsError(
            f"{encoder}: the weights from {source} do not fit the model ({'; '.join(problems)})"
        )
    model.load_state_dict(state, strict=strict)


def _fetch_torchvision(weights_enum: Any) -> dict[str, Tensor]:
    """The default torchvision state dict, from the hub cache or (unless offline) a download."""
    cached = hub_checkpoint_path(weights_enum)
    if not cached.is_file():
        if os.environ.get(OFFLINE_ENV, "").strip() == "1":
            raise OSError(f"{cached} is not cached and {OFFLINE_ENV}=1 forbids downloading")
        timeout = float(os.environ.get(DOWNLOAD_TIMEOUT_ENV, "20"))
        previous = socket.getdefaulttimeout()
        socket.setdefaulttimeout(timeout)  # an unreachable network fails fast instead of hanging
        try:  # torch.hub would unpickle the download with weights_only=False unless told
            return weights_enum.DEFAULT.get_state_dict(progress=False, weights_only=True)
        finally:
            socket.setdefaulttimeout(previous)
    return safe_load(cached, map_location="cpu", key="pretrained")  # a file placed there is untrusted too


def load_pretrained(
    model: nn.Module,
    *,
    encoder: str,
    weights_enum: Any | None,
    pretrained: bool | str,
    weights_path: str | os.PathLike[str] | None,
    strict: bool = True,
    adapt: Callable[[dict[str, Tensor]], dict[str, Tensor]] | None = None,
) -> bool:
    """Load weights into ``model``; return whether any were loaded.

    ``weights_path`` wins when given (a missing file or mismatching keys is an error). Otherwise,
    unless ``pretrained`` is false, the torchvision default weights of ``weights_enum`` are taken
    from the torch hub cache or downloaded (never when ``FORCEVISION_OFFLINE=1``). If that fails,
    ``"auto"`` warns once per encoder name and keeps the random initialisation; ``True`` raises
    :class:`PretrainedWeightsUnavailable`. ``adapt`` may rewrite the state dict before loading.
    """
    mode = parse_pretrained(pretrained, encoder=encoder)
    if rebuilding_from_checkpoint():
        return False
    if weights_path is not None:
        state = load_state_dict_file(weights_path, encoder=encoder)
        if adapt is not None:
            state = adapt(state)
        _apply(model, state, encoder=encoder, source=str(weights_path), strict=strict)
        log.info("%s: loaded weights from %s", encoder, weights_path)
        return True
    if mode is False:
        return False
    try:
        if weights_enum is None:
            raise OSError("no downloadable pretrained weights exist for this encoder")
        state = _fetch_torchvision(weights_enum)
    except Exception as exc:  # noqa: BLE001 - offline, hash, proxy ... all mean "unavailable"
        reason = f"{type(exc).__name__}: {exc}"
        if mode is True:
            raise PretrainedWeightsUnavailable(
                f"{encoder}: pretrained=True but pretrained weights unavailable ({reason}). "
                f"{_how_to(encoder, weights_enum)} Or set pretrained: auto to continue with random "
                "initialisation (with a warning)."
            ) from exc
        if encoder not in _warned:
            _warned.add(encoder)
            msg = (
                f"{encoder}: pretrained weights unavailable ({reason}); using random initialisation, "
                f"so features are NOT ImageNet features and results will differ from the paper. "
                f"{_how_to(encoder, weights_enum)}"
            )
            log.warning(msg)
            warnings.warn(msg, UserWarning, stacklevel=3)
        return False
    if adapt is not None:
        state = adapt(state)
    _apply(model, state, encoder=encoder, source=f"torchvision ({weights_enum.DEFAULT.url})", strict=strict)
    log.info("%s: loaded torchvision weights %s", encoder, weights_enum.DEFAULT)
    return True


def set_frozen(module: nn.Module, frozen: bool = True) -> nn.Module:
    """The one way to freeze (or unfreeze) an encoder: its gradients, its ``frozen`` flag (which keeps a
    :class:`FreezableMixin` in eval mode through ``.train()``) and, when freezing, eval mode."""
    for p in module.parameters():
        p.requires_grad_(not frozen)
    if isinstance(module, FreezableMixin):
        module.frozen = frozen
    if frozen:
        module.eval()
    return module


class FreezableMixin:
    """Keeps a frozen encoder in eval mode even when ``.train()`` is called on it or a parent.

    A frozen backbone must not update BatchNorm statistics nor apply dropout (e.g. VGG's dropout
    between fc6 and fc7), or its "fixed" features would change from call to call.
    """

    frozen: bool = False

    def train(self, mode: bool = True) -> Any:
        nn.Module.train(self, mode)  # type: ignore[arg-type]
        if self.frozen:
            for child in self.children():  # type: ignore[attr-defined]
                child.train(False)
        return self


class ImageInput(nn.Module):
    """uint8 RGB ``[N, 3, H, W]`` → float input for a torchvision backbone.

    ``imagenet``: scale to [0, 1], then ImageNet mean/std (what torchvision weights expect).
    ``reference``: the reference code's raw 0–255 floats in BGR order, no normalisation.
    """

    FORMATS = ("imagenet", "reference")

    def __init__(
        self, input_format: str = "imagenet", channels_last: bool = True, *, encoder: str = ""
    ) -> None:
        super().__init__()
        if input_format not in self.FORMATS:
            raise ValueError(f"{encoder}: input_format must be one of {self.FORMATS}, got {input_format!r}")
        self.input_format = input_format
        self.channels_last = channels_last
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1) * 255.0, persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1) * 255.0, persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"expected RGB images [N, 3, H, W], got shape {tuple(x.shape)}")
        x = x.float()
        # reference: RGB → BGR, values stay 0–255
        x = (x - self.mean) / self.std if self.input_format == "imagenet" else x.flip(1)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return x
