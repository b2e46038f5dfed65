# @package _global_
# state_deformation_tcn on the built-in synthetic phantom benchmark; the depth CNN trains with the head (end_to_end).
defaults:
  - override /data: synthetic_phantom
  - override /model: state_deformation_tcn

task_name: state_deformation_tcn_phantom
train_mode: end_to_end
