# @package _global_
# The intervals' calibration check (issue 14): contact_tcn on the synthetic liver with 24 recordings instead of
# 6, so each split holds four times the presses. Split-conformal calibration is only as good as its
# calibration set. The default benchmark's val block is 36 frames per recording, about one press each, and
# which presses it holds decides the coverage: 0.72-0.97 over six draws. With 24 recordings (864 val frames)
# the default interval covered 0.899 ± 0.013 of test over seeds 0-2, and 0.875 ± 0.029 on a fresh draw
# (data.synthetic.seed=1) (docs/results.md).
#   python -m forcevision -m experiment=calibration_liver seed=0,1,2
defaults:
  - override /data: synthetic_liver
  - override /model: contact_tcn

data:
  synthetic: {n_recordings: 24}

task_name: calibration_liver
