"""Train and evaluate one composition: ``python -m forcevision experiment=rpctcn_liver [overrides]``.

``run(cfg)`` holds the logic (callable from tests and sweeps); ``main()`` is the thin Hydra entry.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from forcevision import discovery
from forcevision.baselines import median_predictions, nearest_frame_predictions
from forcevision.config import to_container
from forcevision.data.features import FeatureCache, canonical_precision, extract_features, feature_statistics
from forcevision.data.windows import evenly_spaced
from forcevision.finetune import finetune_encoders, per_frame_targets
from forcevision.lit.datamodule import ForceDataModule
from forcevision.lit.module import ForceLitModule
from forcevision.metrics import evaluate_arrays, inverse_bin_weights
from forcevision.models.estimator import ForceEstimator
from forcevision.outputs import atomic_write_text, write_metrics, write_predictions
from forcevision.runtime import keep_freed_memory

TRAIN_MODES = ("staged", "end_to_end")


def _instantiate_all(node: Any) -> list[Any]:
    from hydra.utils import instantiate

    if not node:
        return []
    return [instantiate(v) for v in node.values() if v and "_target_" in v]


def run_output_dir(cfg: DictConfig) -> Path:
    """The run's output folder: Hydra's run dir, or ``cfg.output_dir`` outside a Hydra run."""
    try:
        return Path(cfg.paths.output_dir)
    except Exception:  # noqa: BLE001 - outside a Hydra run (e.g. compose() in tests)
        return Path(cfg.get("output_dir", "outputs/run"))


def prepare(cfg: DictConfig) -> tuple[ForceLitModule, ForceDataModule]:
    """Build the estimator, the data module and the Lightning module (staged: fill the feature cache)."""
    if cfg.train_mode not in TRAIN_MODES:
        raise ValueError(f"train_mode: unknown mode '{cfg.train_mode}'; valid: {', '.join(TRAIN_MODES)}")
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)  # same seed → same random init → cache hits
    discovery.discover(plugin_dirs=list(cfg.plugins.dirs or []))
    model_cfg = to_container(cfg.model)
    encoder_seed = cfg.get("encoder_seed")
    estimator = ForceEstimator(**model_cfg, seed=int(cfg.seed if encoder_seed is None else encoder_seed))
    data_cfg = to_container(cfg.data)
    data_cfg["points"] = {**(data_cfg.get("points") or {}), "displacement": estimator.points_displacement}
    dm = ForceDataModule(
        data_cfg,
        estimator.lookbehind,
        estimator.lookahead,
        estimator.input_keys,
        clip_centres=int(cfg.data.clip_centres) if cfg.train_mode == "end_to_end" else None,
    )
    dm.setup()
    train_forces = dm.targets("train")
    module = ForceLitModule(
        model=model_cfg,
        optim=to_container(cfg.optim),
        loss=cfg.loss,
        loss_weighting=str(cfg.get("loss_weighting", "none")),
        loss_weight_scale=float(cfg.get("loss_weight_scale", 20.0)),
        bin_weights=(
            inverse_bin_weights(train_forces, float(cfg.metrics.bin_width))
            if cfg.get("loss_weighting") == "inverse_bin"
            else None
        ),
        target_mean=float(train_forces.mean()) if cfg.normalise_target else 0.0,
        target_std=float(train_forces.std()) if cfg.normalise_target else 1.0,
        max_abs_force=dm.max_abs_force,
        train_median=float(np.median(train_forces)),
        bin_width=float(cfg.metrics.bin_width),
        points=data_cfg["points"],
        plugins=discovery.loaded_plugins(),
        pretrained={slot: bool(enc.pretrained_loaded) for slot, enc in estimator.encoders.items()},
        extract_precision=canonical_precision(cfg.extract.precision),
        estimator=estimator,
    )
    module.finetune_summary = {}
    slots = list((cfg.get("finetune") or {}).get("slots") or [])
    if slots and cfg.train_mode != "staged":
        raise ValueError(
            "finetune.slots: fine-tuning before caching is staged step (a); end_to_end trains "
            "the encoders anyway, so leave finetune.slots empty"
        )
    if slots:
        ft = cfg.finetune
        module.finetune_summary = finetune_encoders(
            estimator.encoders,
            dm.recordings,
            per_frame_targets(dm.splits["train"]),
            per_frame_targets(dm.splits["val"]),
            dm.points,
            slots,
            epochs=int(ft.epochs),
            lr=float(ft.lr),
            weight_decay=float(ft.weight_decay),
            patience=int(ft.patience),
            batch_size=int(ft.batch_size),
            num_workers=int(cfg.data.num_workers),
            accelerator=str(cfg.trainer.accelerator),
            progress=bool(cfg.trainer.get("enable_progress_bar", True)),
        )
    if cfg.train_mode == "staged":
        estimator.encoders.requires_grad_(False)
        features = serve_features(estimator, dm, cfg)
        statistics = feature_statistics(features, dm.training_frames())
    else:  # end_to_end: the initial encoders' statistics over (a sample of) the training frames
        sample = spread_sample(dm.training_frames(), END_TO_END_STATISTICS_FRAMES)
        features = extract_features(
            estimator,
            dm.recordings,
            sample,
            dm.points,
            batch_size=int(cfg.extract.batch_size),
            device=str(cfg.extract.device),
            precision="32",
            progress=False,
        )
        statistics = feature_statistics(features, sample)
    for slot, (mean, std) in statistics.items():
        estimator.standardisers[slot].set_statistics(mean, std)
    return module, dm


#: end_to_end: training frames encoded once (evenly spread) for the standardisers' initial statistics
END_TO_END_STATISTICS_FRAMES = 512


def spread_sample(frames: dict[int, np.ndarray], at_most: int) -> dict[int, np.ndarray]:
    """At most ``at_most`` of the given frames in all, evenly spread over each recording's frames."""
    total = sum(len(v) for v in frames.values())
    if total <= at_most:
        return frames
    return {rec: evenly_spaced(idx, round(len(idx) * at_most / total)) for rec, idx in frames.items()}


def serve_features(
    estimator: ForceEstimator,
    dm: ForceDataModule,
    cfg: DictConfig,
    splits: tuple[str, ...] | None = None,
    precision: str | None = None,
) -> list[dict[str, np.ndarray]]:
    """Encode (or read from the cache) every frame the splits' windows need, as ``cfg.extract`` says
    (``precision`` overrides ``cfg.extract.precision``: evaluation passes the checkpoint's), and make
    the data module serve those features instead of raw frames."""
    features = extract_features(
        estimator,
        dm.recordings,
        dm.frames_needed() if splits is None else dm.frames_needed(splits),
        dm.points,
        batch_size=int(cfg.extract.batch_size),
        device=str(cfg.extract.device),
        precision=canonical_precision(cfg.extract.precision if precision is None else precision),
        num_workers=int(cfg.extract.num_workers),
        cache=FeatureCache(cfg.paths.cache_dir) if cfg.extract.cache else None,
    )
    dm.use_features(features)
    return features


def _prediction_rows(module: ForceLitModule, dm: ForceDataModule) -> list[dict[str, Any]]:
    rows = []
    for split in module.eval_splits:
        for chunk in module.eval_predictions.get(split, []):
            for rec, frame, t, ref, pred in zip(
                chunk["recording"].tolist(),
                chunk["frame"].tolist(),
                chunk["t"].tolist(),
                chunk["reference"].tolist(),
                chunk["prediction"].tolist(),
                strict=True,
            ):
                rows.append(
                    {
                        "split": split,
                        "recording": dm.recordings[rec].name,
                        "frame": frame,
                        "t": t,
                        "reference": f"{ref:.6f}",
                        "prediction": f"{pred:.6f}",
                    }
                )
    return rows


def baselines(
    dm: ForceDataModule, bin_width: float, train_median: float | None = None
) -> dict[str, dict[str, Any]]:
    """The vision-free baselines on the evaluated splits, scored like the model.

    Without training frames in ``dm`` (evaluation from a checkpoint), ``median`` uses the training
    median stored in the checkpoint and ``nearest_frame`` is not defined.
    """
    train_forces = dm.targets("train")
    has_train = len(train_forces) > 0
    out: dict[str, dict[str, Any]] = {"median": {}, "nearest_frame": {}} if has_train else {"median": {}}
    if not has_train and train_median is None:
        return {}
    for split in dm.eval_splits:
        ref = dm.targets(split)
        med = (
            median_predictions(train_forces, len(ref))
            if has_train
            else np.full(len(ref), train_median, np.float32)
        )
        out["median"][split] = evaluate_arrays(ref, med, dm.max_abs_force, bin_width)
        if has_train:
            near = nearest_frame_predictions(
                dm.recordings, dm.splits["train"], dm.splits[split], float(med[0])
            )
            out["nearest_frame"][split] = evaluate_arrays(ref, near, dm.max_abs_force, bin_width)
    return out


def evaluate(trainer: L.Trainer, module: ForceLitModule, dm: ForceDataModule) -> tuple[dict, list[dict]]:
    """Score the module on the data module's evaluation splits; per-split metrics and prediction rows."""
    module.eval_splits = dm.eval_splits
    trainer.test(module, dataloaders=dm.test_dataloader(), verbose=False)
    return dict(module.eval_results), _prediction_rows(module, dm)


def write_figures(
    out_dir: Path, metrics: dict[str, Any], rows: list[dict[str, Any]], loggers: list[Any] = ()
) -> dict[str, Path]:
    """The paper's figures for this run in ``<out_dir>/figures``, also sent to image-capable loggers."""
    from forcevision import plots

    split = "test" if "test" in metrics else next((s for s in ("all", "val") if s in metrics), None)
    if split is None or not rows:
        return {}
    figs = {
        "force_over_time": plots.force_over_time(rows, split),
        "correlation": plots.correlation(rows, split, metrics[split].get("pearson_r")),
        "per_bin_error": plots.per_bin_error(metrics[split]["per_bin"], title=f"{split} split"),
    }
    curves = out_dir / "curves.csv"
    if curves.is_file():
        import csv

        with open(curves) as fh:
            points = [
                (int(r["epoch"]), float(r["test_mae"])) for r in csv.DictReader(fh) if r.get("test_mae")
            ]
        figs["mae_against_epoch"] = plots.mae_against_epoch({"model": points})
    for name, fig in figs.items():
        for logger in loggers:
            experiment = getattr(logger, "experiment", None)
            if hasattr(experiment, "add_figure"):  # TensorBoard
                experiment.add_figure(name, fig)
            elif hasattr(logger, "log_image"):  # Weights & Biases
                logger.log_image(key=name, images=[fig])
    return {
        f"figure {name}": plots.save(fig, out_dir / "figures" / f"{name}.png") for name, fig in figs.items()
    }


def write_outputs(
    out_dir: Path, metrics: dict[str, Any], rows: list[dict[str, Any]], **extra: Path
) -> dict[str, Path]:
    """Write metrics.json and predictions.csv (atomically), print the summary and where things are."""
    paths = {
        **({"config": out_dir / "config.yaml"} if (out_dir / "config.yaml").exists() else {}),
        "metrics": write_metrics(out_dir / "metrics.json", metrics),
        "predictions": write_predictions(out_dir / "predictions.csv", rows),
        **extra,
    }
    _print_summary(metrics, paths)
    return paths


def _print_summary(metrics: dict[str, Any], paths: dict[str, Path]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="force estimation (N)")
    for col in ("model / baseline", "split", "MAE", "% of max", "Pearson r", "n"):
        table.add_column(col)

    def fmt(x: Any, spec: str) -> str:
        return "—" if x is None else format(x, spec)

    rows = [("model", metrics)] + [(f"baseline: {k}", v) for k, v in metrics["baselines"].items()]
    for label, block in rows:
        for split in ("val", "test", "all"):
            if split in block:
                m = block[split]
                table.add_row(
                    label,
                    split,
                    fmt(m["mae"], ".3f"),
                    fmt(m["percent_of_max"], ".2f"),
                    fmt(m["pearson_r"], ".3f"),
                    str(m["n"]),
                )
    console = Console()
    console.print(table)
    for name, path in paths.items():
        console.print(f"{name}: {path}", soft_wrap=True, highlight=False)


def run(cfg: DictConfig) -> dict[str, Any]:
    """Train, evaluate val and test with the best checkpoint, write the run outputs; return metrics."""
    started = time.perf_counter()
    keep_freed_memory()  # no page-fault storm from re-mapped activations (forcevision/runtime.py)
    out_dir = run_output_dir(cfg)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    module, dm = prepare(cfg)

    from hydra.utils import instantiate

    trainer: L.Trainer = instantiate(
        cfg.trainer,
        callbacks=_instantiate_all(cfg.get("callbacks")),
        logger=_instantiate_all(cfg.get("logger")) or False,
    )
    trainer.fit(module, datamodule=dm)
    best = getattr(trainer.checkpoint_callback, "best_model_path", "") if trainer.checkpoint_callback else ""
    if best:
        state = torch.load(best, map_location=module.device, weights_only=False)["state_dict"]
        module.load_state_dict(state)
    results, rows = evaluate(trainer, module, dm)

    metrics: dict[str, Any] = dict(results)
    metrics["baselines"] = baselines(dm, float(cfg.metrics.bin_width))
    metrics["pretrained"] = dict(module.hparams.pretrained)
    if module.finetune_summary:
        metrics["finetune"] = module.finetune_summary
    metrics["max_abs_force"] = dm.max_abs_force
    metrics["split"] = {
        "method": str(cfg.data.split.method),
        **{s: int(sum(len(i) for _, i in dm.splits[s])) for s in ("train", "val", "test")},
    }
    metrics["train_mode"] = str(cfg.train_mode)
    metrics["extract_precision"] = str(module.hparams.extract_precision)
    if dm.rest_sources:
        metrics["rest_depth"] = dict(dm.rest_sources)
    metrics["wall_time_s"] = round(time.perf_counter() - started, 2)
    figures = write_figures(out_dir, metrics, rows, list(trainer.loggers))
    write_outputs(out_dir, metrics, rows, **({"checkpoint": Path(best)} if best else {}), **figures)
    return metrics


def _hydra_entry(cfg: DictConfig) -> float | None:
    metrics = run(cfg)
    test = metrics.get("test") or {}
    value = test.get("mae")
    return float(value) if value is not None and np.isfinite(value) else None


def main() -> None:
    """Console entry: discover plugins, expose their components as config options, run Hydra."""
    import hydra

    from forcevision.config import register_component_configs
    from forcevision.paths import config_dir

    discovery.discover()
    register_component_configs()
    hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="train")(_hydra_entry)()


if __name__ == "__main__":
    main()
