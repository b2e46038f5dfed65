# @package _global_
# state_tcn on the built-in synthetic phantom benchmark: the robot state (tool-tip position) alone, no images.
defaults:
  - override /data: synthetic_phantom
  - override /model: state_tcn

task_name: state_tcn_phantom
