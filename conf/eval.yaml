# usage: python -m forcevision eval ckpt_path=FILE [data=NAME] [data.root=DIR] [data.split=all] [key=value …]
# Evaluate a checkpoint on any data: it needs nothing but the checkpoint and the recordings.
# data.split=all evaluates every window of the given recordings (else the data config's val and test).
defaults:
  - _self_
  - data: synthetic_liver
  - paths: default
  - hydra: default

task_name: eval
ckpt_path: ???
accelerator: auto
extract:
  batch_size: 8
  precision: null    # null → the precision the checkpoint was trained with (its features); auto | 32 | bf16 | int8
                     # (int8: image encoders as int8 graphs calibrated on 32 training frames, kept in paths.cache_dir/int8)
  device: auto
  num_workers: 0
  cache: false
metrics:
  bin_width: null    # null → the checkpoint's
  angle_above_n: 10.0  # a 3-axis checkpoint (model.target=xyz): the angle error is scored above this |F| (N)
# progress bars are drawn on a terminal only; quiet: true (or FORCEVISION_QUIET=1) turns them off, the summary stays
quiet: false

hydra:
  help:
    template: ${forcevision.help:eval}
