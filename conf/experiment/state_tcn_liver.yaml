# @package _global_
# state_tcn on the built-in synthetic liver benchmark: the robot state (tool-tip position) alone, no images.
defaults:
  - override /data: synthetic_liver
  - override /model: state_tcn

task_name: state_tcn_liver
