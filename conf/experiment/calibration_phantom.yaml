# @package _global_
# calibration_liver on the phantom preset: contact_tcn, 24 recordings, nothing selected on val (its coverage
# has not been measured yet).
#   python -m forcevision -m experiment=calibration_phantom seed=0,1,2
defaults:
  - override /data: synthetic_phantom
  - override /model: contact_tcn

data:
  synthetic: {n_recordings: 24}

callbacks:
  early_stopping: null
  model_checkpoint: {monitor: null}

task_name: calibration_phantom
