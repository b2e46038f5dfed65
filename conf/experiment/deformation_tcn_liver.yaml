# @package _global_
# deformation_tcn on the built-in synthetic liver benchmark; the depth CNN trains with the head (end_to_end).
defaults:
  - override /data: synthetic_liver
  - override /model: deformation_tcn

task_name: deformation_tcn_liver
train_mode: end_to_end
