# @package _global_
# deformation_tcn on the built-in synthetic phantom benchmark; the depth CNN trains with the head (end_to_end).
defaults:
  - override /data: synthetic_phantom
  - override /model: deformation_tcn

task_name: deformation_tcn_phantom
train_mode: end_to_end
