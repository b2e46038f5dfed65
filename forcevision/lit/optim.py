"""The optimiser and learning-rate schedule of ForceLitModule, from its ``optim`` config."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import torch
from torch import nn

__all__ = ["build_optimizers"]


def build_optimizers(
    optim: Mapping[str, Any] | None, params: Iterable[nn.Parameter], max_epochs: int = 1
) -> Any:
    """An optimiser (adam, adamw, sgd), or Lightning's optimiser/scheduler dict when ``optim.scheduler`` is
    ``cosine`` (over ``max_epochs``) or ``step``; what ``configure_optimizers`` returns."""
    optim = dict(optim or {})
    name = optim.get("name", "adam")
    params = list(params)
    lr, wd = float(optim.get("lr", 1e-3)), float(optim.get("weight_decay", 0.0))
    if name == "adam":
        opt = torch.optim.Adam(params, lr=lr, weight_decay=wd)
    elif name == "adamw":
        opt = torch.optim.AdamW(params, lr=lr, weight_decay=wd)
    elif name == "sgd":
        opt = torch.optim.SGD(params, lr=lr, weight_decay=wd, momentum=float(optim.get("momentum", 0.9)))
    else:
        raise ValueError(f"optim.name: unknown optimiser '{name}'; valid: adam, adamw, sgd")
    scheduler = optim.get("scheduler", "none")
    if scheduler in (None, "none"):
        return opt
    if scheduler == "cosine":
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(int(max_epochs), 1))
    elif scheduler == "step":
        sched = torch.optim.lr_scheduler.StepLR(
            opt, step_size=int(optim.get("step_size", 1000)), gamma=float(optim.get("gamma", 0.1))
        )
    else:
        raise ValueError(f"optim.scheduler: unknown scheduler '{scheduler}'; valid: none, cosine, step")
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}
