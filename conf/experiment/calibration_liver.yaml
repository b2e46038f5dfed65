# @package _global_
# The intervals' calibration check: contact_tcn on the synthetic liver with 24 recordings instead of 6, so
# each split holds four times the presses, and nothing selected on val, so the val frames calibrate a model
# that none of them chose (split conformal needs calibration frames the model does not depend on).
# - Split-conformal calibration is only as good as its calibration set: the default benchmark's val block
#   holds about one press per recording, and which presses it holds decides the coverage.
# - By default val also picks the best epoch and stops training; the epoch kept is then the one whose val
#   residuals happened to be smallest, and intervals calibrated on them are optimistic. Here training runs
#   all its epochs and keeps the last.
# Measured coverage: docs/results.md (tests/slow/test_interval_calibration.py runs seed k on draw k).
#   python -m forcevision -m experiment=calibration_liver seed=0,1,2
# Another specimen: data=synthetic_phantom (runs land in multirun/calibration_phantom/…).
defaults:
  - override /data: synthetic_liver
  - override /model: contact_tcn

data:
  synthetic: {n_recordings: 24}

callbacks:
  early_stopping: null             # no early stopping on val ...
  model_checkpoint: {monitor: null}  # ... and best.ckpt is the last epoch's, not val's best

task_name: calibration_${oc.select:data.synthetic.preset,custom}   # the run folder names the specimen
