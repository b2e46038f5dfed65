"""The paper's Table 1 claim, checked on a finished ablation sweep: single frame worst, both slots best,
every temporal model below the median baseline.

An experiment names which of its models plays which part (``hydra.callbacks.results_table.ordering``):

.. code-block:: yaml

    ordering:
      single: single_frame_change_lite        # one frame of the image slot
      image: change_tcn_lite                  # the image slot → TCN  (RGB-TCN)
      depth: dh_tcn                           # the depth slot → TCN  (PC-TCN)
      both: [change_dh_tcn_lite, change_dh_attention_tcn_lite]   # RPC-TCN candidates (e.g. one per fusion)

When ``both`` lists several compositions, the one with the lowest mean **validation** MAE is the RPC-TCN
of the check, so choosing the fusion never looks at the test blocks. The checks compare test means over
seeds; the spreads are printed beside them, so a margin inside the spread reads as one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["MissingModels", "OrderingRoles", "check_ordering", "ordering_markdown", "roles_from_config"]

MEDIAN_ROW = "baseline: median"


class MissingModels(ValueError):
    """The sweep lacks a model the check needs (e.g. it ran a subset of the experiment's models)."""


@dataclass(frozen=True)
class OrderingRoles:
    """Which sweep model plays which part of the paper's ablation."""

    single: str
    image: str
    depth: str
    both: tuple[str, ...]

    def models(self) -> tuple[str, ...]:
        """Every model the check reads, in the table's order."""
        return (self.single, self.image, self.depth, *self.both)


def roles_from_config(ordering: Mapping[str, Any] | None) -> OrderingRoles | None:
    """The roles from a config mapping (``single``, ``image``, ``depth``, ``both``); ``None`` → no check.

    ``both`` may be one name or a list of candidates. A missing or unknown key is a clear error naming it.
    """
    if ordering is None:
        return None
    key = "hydra.callbacks.results_table.ordering"
    known = {"single", "image", "depth", "both"}
    unknown = sorted(set(ordering) - known)
    if unknown:
        raise ValueError(f"{key}: unknown key(s) {unknown}; expected {sorted(known)}")
    missing = sorted(known - set(ordering))
    if missing:
        raise ValueError(f"{key}: missing key(s) {missing}; every part of the check needs a model")
    both = ordering["both"]
    candidates = (str(both),) if isinstance(both, str) else tuple(str(b) for b in both)
    if not candidates:
        raise ValueError(f"{key}.both: give at least one two-slot model")
    return OrderingRoles(str(ordering["single"]), str(ordering["image"]), str(ordering["depth"]), candidates)


def _by_model(rows: Sequence[Mapping[str, Any]]) -> dict[str, Mapping[str, Any]]:
    return {str(r["model"]): r for r in rows}


def check_ordering(
    roles: OrderingRoles, test_rows: Sequence[Mapping[str, Any]], val_rows: Sequence[Mapping[str, Any]]
) -> dict[str, Any]:
    """Pick RPC-TCN among ``roles.both`` by mean val MAE, then the three claims on the test means.

    ``*_rows`` are :func:`forcevision.runner.ablation.summarise` rows of the same sweep. A model the sweep lacks in
    either split is a clear error naming it.
    """
    test, val = _by_model(test_rows), _by_model(val_rows)
    for split, rows in (("test", test), ("val", val)):
        absent = [m for m in (*roles.models(), MEDIAN_ROW) if m not in rows]
        if absent:
            raise MissingModels(f"paper ordering: the sweep has no {split} results for {absent}")
    both = min(roles.both, key=lambda m: float(val[m]["mae"]))

    def mae(model: str) -> float:
        return float(test[model]["mae"])

    temporal = (roles.image, roles.depth, both)
    median = mae(MEDIAN_ROW)
    checks = {
        "single_frame_worst": all(mae(roles.single) > mae(m) for m in temporal),
        "both_slots_best": mae(both) <= min(mae(roles.image), mae(roles.depth)),
        "temporal_below_median": all(mae(m) < median for m in temporal),
    }
    parts = {"single": roles.single, "image": roles.image, "depth": roles.depth, "both": both}
    return {
        "parts": parts,
        "chosen_on_val": {m: float(val[m]["mae"]) for m in roles.both},
        "test": {
            m: {"mae": mae(m), "mae_std": test[m].get("mae_std"), "pearson_r": test[m].get("pearson_r")}
            for m in (*parts.values(), MEDIAN_ROW)
        },
        "checks": checks,
        "holds": all(checks.values()),
    }


def ordering_markdown(result: Mapping[str, Any]) -> str:
    """The check as a markdown section: the parts' test MAE, the val choice, and each claim ✓/✗."""
    parts, test = result["parts"], result["test"]
    label = {
        "single": "single frame",
        "image": "image slot → TCN",
        "depth": "depth slot → TCN",
        "both": "both slots → TCN",
    }
    lines = [
        "### The paper's ordering (test MAE, mean ± std over seeds)",
        "",
        "| part | model | MAE (N) | Pearson r |",
        "| --- | --- | --- | --- |",
    ]
    for part, model in parts.items():
        row = test[model]
        std = "—" if row["mae_std"] is None else f"{row['mae_std']:.3f}"
        r = "—" if row["pearson_r"] is None else f"{row['pearson_r']:.3f}"
        lines.append(f"| {label[part]} | {model} | {row['mae']:.3f} ± {std} | {r} |")
    lines.append(f"| baseline | median | {test[MEDIAN_ROW]['mae']:.3f} | — |")
    chosen = ", ".join(f"{m} {v:.3f} N" for m, v in result["chosen_on_val"].items())
    lines += ["", f"Both-slot model chosen on val MAE ({chosen}): **{parts['both']}**.", ""]
    words = {
        "single_frame_worst": "single frame worst",
        "both_slots_best": "both slots ≤ min(image slot, depth slot)",
        "temporal_below_median": "every temporal model below the median",
    }
    lines += [f"- {'✓' if ok else '✗'} {words[name]}" for name, ok in result["checks"].items()]
    lines.append(f"- the ordering {'holds' if result['holds'] else 'does not hold'}")
    return "\n".join(lines) + "\n"
