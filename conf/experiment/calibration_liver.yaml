# @package _global_
# The intervals' calibration check (issue 14): contact_tcn on the synthetic liver with 24 recordings instead of
# 6, so each split holds four times the presses, and nothing selected on val, so the val frames calibrate a
# model that none of them chose (split conformal needs calibration frames the model does not depend on).
# - Split-conformal calibration is only as good as its calibration set. The default benchmark's val block is
#   36 frames per recording, about one press each, and which presses it holds decides the coverage: 0.72-0.97
#   over six draws.
# - By default val also picks the best epoch and stops training; the epoch kept is then the one whose val
#   residuals happened to be smallest, and intervals calibrated on them are optimistic. Here training runs
#   its 40 epochs and keeps the last.
# Seed k on draw k (tests/slow/test_interval_calibration.py, docs/results.md): the default Mondrian interval
# covers 0.907 / 0.876 / 0.933 of test, and 0.898 / 0.905 / 0.921 of the test frames at or above 20 N
# (intervals.scale=magnitude: 0.903 / 0.873 / 0.921, and 0.773 / 0.708 / 0.776 at or above 20 N).
#   python -m forcevision -m experiment=calibration_liver seed=0,1,2
defaults:
  - override /data: synthetic_liver
  - override /model: contact_tcn

data:
  synthetic: {n_recordings: 24}

callbacks:
  early_stopping: null             # no early stopping on val ...
  model_checkpoint: {monitor: null}  # ... and best.ckpt is the last epoch's, not val's best

task_name: calibration_liver
