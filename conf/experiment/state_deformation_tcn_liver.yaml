# @package _global_
# state_deformation_tcn on the built-in synthetic liver benchmark; the depth CNN trains with the head (end_to_end).
defaults:
  - override /data: synthetic_liver
  - override /model: state_deformation_tcn

task_name: state_deformation_tcn_liver
train_mode: end_to_end
