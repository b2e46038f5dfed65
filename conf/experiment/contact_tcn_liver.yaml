# @package _global_
# contact_tcn on the built-in synthetic liver benchmark: indentation from the rest depth and the kinematics.
defaults:
  - override /data: synthetic_liver
  - override /model: contact_tcn

task_name: contact_tcn_liver
