# @package _global_
# contact_tcn on the built-in synthetic phantom benchmark: indentation from the rest depth and the kinematics.
defaults:
  - override /data: synthetic_phantom
  - override /model: contact_tcn

task_name: contact_tcn_phantom
